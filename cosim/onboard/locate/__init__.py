"""Where the phone is: models of what the frames say, acquisition, planner and stop rule.

Kept apart as BoTorch keeps models, acquisition and optimisation: `gp.py` (the
paper's GP over RSSI), `acquisition.py` (expected improvement and the
candidates), `planner.py` (Algorithm 1: which loiter next), `scan.py` (the
initial zig-zag), `stop_rule.py` and `area.py`. Pure numerics on the
vehicle's clock: no MAVLink, no capture readers, no simulation.
"""
