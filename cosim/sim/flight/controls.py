"""What the autopilot (or a HIL bridge) commands the airframe with, and what full throttle means."""

from __future__ import annotations

from typing import NamedTuple

MOTOR_MAX_VOLTS = 12.6  # <maxvolts> of aircraft/ebee/Engines/ebee_motor.xml (full 3S pack)


class Controls(NamedTuple):
    """What the autopilot (or a HIL bridge) commands; normalised, dimensionless.

    roll: -1..1, + rolls right (right elevon trailing edge up, left down).
    pitch: -1..1, + pitches nose up (both elevons trailing edge up).
    throttle: 0..1, ESC duty (the motor sees duty * supply voltage).

    A NamedTuple, not a frozen dataclass: the autopilot makes one 60 times a second,
    and a frozen dataclass costs three times as much to build.
    """

    roll: float
    pitch: float
    throttle: float

    @classmethod
    def from_elevons(cls, left: float, right: float, throttle: float) -> "Controls":
        """Elevon deflections (-1..1 each, + = trailing edge up) -> roll/pitch.

        pitch = (left + right) / 2 (symmetric part), roll = (right - left) / 2.
        """
        return cls(roll=0.5 * (right - left), pitch=0.5 * (left + right), throttle=throttle)

    def elevons(self) -> tuple[float, float]:
        """(left, right) elevon commands, -1..1, + = trailing edge up (before saturation)."""
        return self.pitch - self.roll, self.pitch + self.roll
