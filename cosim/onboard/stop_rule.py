"""The paper's stopping rule: stop when a few successive estimates fall inside the
same neighbourhood of radius delta ("Practical Issues").

We read "the same neighbourhood" as: the last K estimates all lie within delta of
their centroid. Defaults K = 4, delta = 25 m (the paper gives no numbers; 25 m is
half the paper's mean 5-minute error and about the candidate spacing of 350
random points in 1 km^2, so a stable estimate cannot be a one-candidate wobble).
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
