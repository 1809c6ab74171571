"""One check for the numbers a user (or a scenario) hands the simulation."""

from __future__ import annotations

import math

from cosim.errors import UserError


def finite(name: str, value, lo: float | None = None, hi: float | None = None, open_lo: bool = False) -> float:
    """`value` as a float; UserError naming `name` and the value if it is not a finite
    number or lies outside [lo, hi] (lo excluded when open_lo)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise UserError(f"{name} = {value!r} is not a number") from None
    if not math.isfinite(v):
        raise UserError(f"{name} = {value!r} is not a finite number")
    if lo is not None and (v <= lo if open_lo else v < lo):
        raise UserError(f"{name} = {value!r} must be {'>' if open_lo else '>='} {lo:g}")
    if hi is not None and v > hi:
        raise UserError(f"{name} = {value!r} must be <= {hi:g}")
    return v
