"""Why the tuned controllers behave as they do in docs/fair-compare (docs/comparison.md).

    python docs/fair_checks.py

On Example 2 case 1 with the tuned gains of docs/fair-tune/, in the sampled engine:

1. Saturation (u_max = 10 % of the paper law's peak |u|): the tuned law with and
   without its disturbance observers (the observer integrates the u the law computed,
   the plant gets the clipped one: the difference looks like a disturbance), the same
   law told the limit (``u_max``, docs/law.md §8), and the tuned ADRC with and without
   pyadrc's own magnitude limit ``m_lim`` (its ESO then sees the clipped u).
2. Noise (std 1e-2 on every state): the tuned law and the same law with its fractional
   terms removed (``l2 = l3 = 0``, linear near zero), to size what the fractional
   powers of (52) add to the chattering.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import dataclasses  # noqa: E402

from ftcf_fmu import metrics  # noqa: E402
from ftcf_fmu.engines.sampled import simulate_sampled  # noqa: E402
from ftcf_fmu.errors import ConditionWarning  # noqa: E402
from ftcf_fmu.scenario import load_scenario  # noqa: E402
from ftcf_fmu.studies.compare import sampled_controller  # noqa: E402
from ftcf_fmu.studies.fairness import (  # noqa: E402
    CONDITIONS,
    condition_scenario,
    fair_controllers,
    load_tunings,  # noqa: E402
)

TUNINGS = [
    ROOT / "docs" / "fair-tune" / d / "fair_tuning.json"
    for d in ("paper-cases-law-pid", "paper-cases-ft-adrc")
]


def line(label: str, sc, ctrl) -> None:
    tr = simulate_sampled(sc, controller=ctrl)
    late = tr.time >= sc.after
    print(
        f"   {label:<40} IAE {metrics.iae(tr.time, tr.error):8.4g}   max|e| for "
        f"t >= {sc.after:g}: {np.max(np.abs(tr.error[late])):9.3g}   TV(u)/s "
        f"{metrics.chattering(tr.time, tr.u):8.4g}"
    )


def main() -> None:
    warnings.simplefilter("ignore", ConditionWarning)
    sc = load_scenario(ROOT / "scenarios" / "ex2_case1.toml")
    tuned = dict(fair_controllers(sc, load_tunings(TUNINGS)))
    law, adrc = tuned["paper"], tuned["adrc"]
    peak = metrics.peak(simulate_sampled(sc).u)
    sat = condition_scenario(sc, CONDITIONS[3], peak)
    print(f"1. {sc.name}, saturated at u_max = {sat.loop.u_max:.4g}")
    line("law (52), tuned", sat, sampled_controller(law, 2))
    line("the same without observers", sat, sampled_controller(law.replace(observers=False), 2))
    line(
        "the same told the limit (u_max)",
        sat,
        sampled_controller(law.replace(u_max=sat.loop.u_max), 2),
    )
    line("ADRC, tuned", sat, sampled_controller(adrc, 2))
    limited = dataclasses.replace(adrc, u_max=sat.loop.u_max)
    line("the same with pyadrc's m_lim = +-u_max", sat, sampled_controller(limited, 2))
    noisy = condition_scenario(sc, CONDITIONS[2], peak)
    print(f"2. {sc.name}, noise std {CONDITIONS[2].noise_std:g} on every state")
    line("law (52), tuned", noisy, sampled_controller(law, 2))
    linear = law.replace(l2=[0.0] * 2, l3=[0.0] * 2)
    line("the same with l2 = l3 = 0", noisy, sampled_controller(linear, 2))
    line("(clean loop) law (52), tuned", sc, sampled_controller(law, 2))
    line("(clean loop) the same with l2 = l3 = 0", sc, sampled_controller(linear, 2))


if __name__ == "__main__":
    main()
