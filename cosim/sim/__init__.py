"""The simulated world; the onboard side only meets it through MAVLink bytes and frames.

- `flight/`   the aircraft: JSBSim airframe, trim, atmosphere, battery, GPS, the
  ArduPlane-like autopilot (modes, L1, TECS, attitude loops), the flight card.
- `radio/`    phones and the channel: emitters, path loss and shadowing, the
  simulated sniffer, pcap writers, surveys. Nothing here flies.
- `mavlink/`  the ArduPlane-compatible vehicle endpoint and its mission and
  parameter protocols; it wraps a `flight` vehicle and knows no radio.
"""
