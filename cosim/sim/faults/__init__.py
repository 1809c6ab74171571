"""Fault injection on the simulation side of the MAVLink door (the scenario's `faults:`).

`link.py` hurts the in-memory link (loss, latency, reordering, corrupted bytes),
`sniffer.py` the simulated sniffer (stall, garbage), `vehicle.py` the aircraft
(GPS, battery, gust) through `VehicleFaultHooks`. `FaultLog` records what fired,
for the run's summary. None of them is built for a run without faults.
"""
