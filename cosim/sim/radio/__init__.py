"""The simulated radio: phones that probe, the channel, and what the drone's sniffer hears.

`emitters.py` (probe schedules, MAC randomisation, walks), `phones.py` (phone
models: information elements, address lifetimes, sequence counters), `channel.py` and
`shadowing.py` (log-distance path loss, correlated shadowing, fast fading,
frame loss; the paper's empirical channel), `sniffer_sim.py` (frames heard
along a track), `pcap_writer.py`, `survey.py`. Takes positions, never flies.
"""
