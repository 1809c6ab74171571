"""cosim: a JSBSim co-simulation of a fixed-wing UAV locating WiFi devices, and the onboard software it proves."""

__version__ = "0.1.0"
