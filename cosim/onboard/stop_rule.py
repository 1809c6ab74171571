"""The paper's stopping rule: stop when a few successive estimates fall inside the
same neighbourhood of radius delta ("Practical Issues").

We read "the same neighbourhood" as: the last K estimates all lie within delta of
their centroid. The paper gives no numbers. Defaults (PlannerParams) K = 6,
delta = 20 m, chosen on the test world of tests/test_planner.py (1 km^2, 40
seeds; see docs/benchmarks.d/locator.md): K=4/25 m stops at ~5.3 min with mean
error 59 m and 5 runs over 100 m; K=6/20 m stops at ~7 min with mean 35 m, none
over 80 m; K=8/20 m at ~9 min with 27 m. Estimates only count when new data
arrived, and the planner also asks that EI exploit the estimate (planner.py).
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
