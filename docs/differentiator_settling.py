"""The settling times of docs/law.md §9.2: ``python docs/differentiator_settling.py``.

The differentiator of ``ftcf_fmu.core.differentiator`` (order 2, L = 2, no input term)
on ``y = sin t`` from ``w_1(0) = y'(0) + e0``, RK4 at h = 0.2 ms for 6 s, one batch row
per ``e0``: the last time ``|w_1 - y'| > 1e-3``, with the uniform term (bandwidth 10,
degree 0.1) and without it (bandwidth 1e-6: Levant's terms alone). About 30 s.
"""

import numpy as np

from ftcf_fmu.core.differentiator import DifferentiatorParams, differentiator_rhs

E0 = (1.0, 10.0, 100.0, 1000.0)


def settling(p: DifferentiatorParams, e0s, *, h=2e-4, stop=6.0, tol=1e-3):
    """The last time ``|w_1 - y'| > tol`` of each run, and each run's final error
    (tests/test_output_feedback.py runs it too)."""
    e0s = np.asarray(e0s, dtype=float)
    w = np.zeros((e0s.size, p.order + 1))
    w[:, 1] = 1.0 + e0s
    args = (p.n, p.k_levant, p.p_levant, p.k_uniform, p.p_uniform)

    def f(t, w):
        return differentiator_rhs(w, np.sin(t), 0.0, *args)

    last = np.zeros(e0s.size)
    for k in range(int(round(stop / h))):
        t = k * h
        k1 = f(t, w)
        k2 = f(t + h / 2, w + h / 2 * k1)
        k3 = f(t + h / 2, w + h / 2 * k2)
        k4 = f(t + h, w + h * k3)
        w = w + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        last[~(np.abs(w[:, 1] - np.cos(t + h)) <= tol)] = t + h
    return last, np.abs(w[:, 1] - np.cos(stop))


if __name__ == "__main__":
    print("| e0 | " + " | ".join(f"{e:g}" for e in E0) + " |")
    print("|---|" + "---|" * len(E0))
    for label, omega in (("with the uniform term", 10.0), ("Levant's terms alone", 1e-6)):
        p = DifferentiatorParams(n=3, order=2, lipschitz=2.0, bandwidth=omega, degree=0.1)
        t, _ = settling(p, E0)
        cells = [f"{v:.2f} s" if v < 6.0 else "> 6 s" for v in t]
        print(f"| {label} | " + " | ".join(cells) + " |")
