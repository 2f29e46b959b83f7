"""Studies built on the engines: the paper's reproduction, comparisons, tuning, the fair
comparison, the fixed-time study and sweeps."""
