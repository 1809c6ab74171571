"""The one error a bridge raises when it cannot go on (the CLI turns it into a UserError)."""


class BridgeError(RuntimeError):
    """A silent or vanished peer, a port that cannot be bound, a physics state that diverged."""


class PeerClosed(BridgeError):
    """The autopilot closed its connection (PX4 SITL stopped or restarted)."""
