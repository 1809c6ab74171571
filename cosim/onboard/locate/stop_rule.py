"""The paper's stopping rule: stop when a few successive estimates fall inside the
same neighbourhood of radius delta ("Practical Issues").

We read "the same neighbourhood" as: the last K estimates all lie within delta of
their centroid. The paper gives no numbers. Defaults (PlannerParams) K = 10,
delta = 25 m, and at least 60 frames heard, chosen on the closed-loop
co-simulation (paper-single and two unseen scenarios, 40 seeds each; the study
is docs/benchmarks.md, the localisation study). Why K = 10: a decision is made at every
frame, about 4 per 60 m loiter circle, so K = 4 stops after one circle on a
false shadowing peak; estimates of a GP with l = 200 m move slowly, so
"stable" needs a streak spanning several circles, not a tighter delta.
Estimates only count when new data arrived, and the planner also asks that EI
exploit the estimate (planner.py).
"""

from __future__ import annotations

import numpy as np


def is_stable(estimates_en: np.ndarray, k_stable: int, delta_m: float) -> bool:
    """estimates_en (k,2) m in time order -> True if the last k_stable are within delta_m of their centroid."""
    est = np.asarray(estimates_en, float).reshape(-1, 2)
    if len(est) < k_stable:
        return False
    last = est[-k_stable:]
    return bool(np.all(np.linalg.norm(last - last.mean(axis=0), axis=1) <= delta_m))
