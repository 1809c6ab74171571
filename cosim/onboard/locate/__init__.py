"""Where the phone is: models of what the frames say, acquisition, planner and stop rule.

Kept apart as BoTorch keeps models, acquisition and optimisation. The paper's
method (`planner.method: paper`): `gp.py` (GP over RSSI), `acquisition.py`
(expected improvement, candidates), `planner.py` (Algorithm 1: which loiter
next), `stop_rule.py`. The Bayesian locator (`bayes`): `radio_model.py` (the
onboard radio beliefs), `bayes.py` (the position posterior), `silence.py` and
`rhythm.py` (silence as evidence), `information.py` (what a loiter would
teach), `bayes_planner.py` (gain per second of flight, the region stop rule),
`crb.py` (the bound). Shared: `scan.py` (the zig-zag), `area.py`. Pure
numerics on the vehicle's clock: no MAVLink, no capture readers, no simulation.
"""
