"""Where the onboard side's probe requests come from, as `cosim.frames.Frame`s.

`sniffer.py` (pcap / pcapng files and live monitor interfaces), `radiotap.py`
and `pcap.py` (the readers), `frame_sources.py` (frames on the vehicle's
clock for the mission), `associate.py` (frames grouped into devices behind
random addresses) and `channel_fit.py` (fitting the log-distance channel
to a survey's frames). Speaks no MAVLink; locates nothing.
"""
