"""The search area: ENU rectangle [0, width_m] x [0, height_m] from the scenario origin."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim.errors import UserError


@dataclass(frozen=True)
class Area:
    """Search area, east [0, width_m] x north [0, height_m], metres. An empty area is a UserError."""

    width_m: float
    height_m: float

    def __post_init__(self):
        for name in ("width_m", "height_m"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                raise UserError(f"area.{name} must be a finite number of metres > 0, got {v!r} (empty area)")

    @property
    def side_m(self) -> float:
        """The longer side: the unit of the paper's scaled length-scale."""
        return float(max(self.width_m, self.height_m))

    def contains(self, east_m: float, north_m: float, margin_m: float = 0.0) -> bool:
        """Is (east, north) inside the area grown by margin_m on every side?"""
        return (-margin_m <= east_m <= self.width_m + margin_m) and (-margin_m <= north_m <= self.height_m + margin_m)

    def clip(self, points: np.ndarray) -> np.ndarray:
        """points (m,2) -> clipped into the area (m,2)."""
        return np.clip(points, (0.0, 0.0), (self.width_m, self.height_m))
