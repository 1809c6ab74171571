"""Actuator mapping files: autopilot outputs -> our elevons and throttle.

Like px4-jsbsim-bridge's `configs/*.xml` <actuators> block, a small YAML file
says which output channel drives what, with scale, offset and reversal:

```yaml
input: pwm                 # pwm: microseconds (ArduPilot servo packet); normalized: -1..1 (PX4)
outputs:
  left_elevon:  {channel: 1, reversed: false, pwm_min: 1000, pwm_trim: 1500, pwm_max: 2000}
  right_elevon: {channel: 2}
  throttle:     {channel: 3, pwm_min: 1000, pwm_max: 2000}
```

`channel` is 1-based for both firmwares: ArduPilot's SERVOn, PX4's
HIL_ACT_FUNCn / PWM_MAIN_FUNCn (controls[n-1] of HIL_ACTUATOR_CONTROLS).
Elevons map to -1..1 with + = trailing edge up (our `Controls.from_elevons`
convention); throttle to 0..1. value = clip(sign * (normalised * scale + offset)).

A frame in which any mapped channel is not finite, or a PWM is outside
[pwm_valid_min, pwm_valid_max] (ArduPilot sends 0 on a channel it does not
drive), is invalid: the bridge counts it and applies `SAFE` (throttle 0,
surfaces neutral) for that frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from cosim.errors import UserError

AIRCRAFT_HIL_DIR = Path(__file__).resolve().parents[2] / "aircraft" / "ebee" / "hil"
OUTPUTS = ("left_elevon", "right_elevon", "throttle")
_CHANNEL_KEYS = {"channel", "reversed", "scale", "offset", "pwm_min", "pwm_trim", "pwm_max"}


@dataclass(frozen=True)
class ChannelMap:
    channel: int  # 1-based
    reversed: bool = False
    scale: float = 1.0
    offset: float = 0.0
    pwm_min: float = 1000.0
    pwm_trim: float = 1500.0
    pwm_max: float = 2000.0


@dataclass(frozen=True)
class Demand:
    """Mapped surface/throttle demand: elevons -1..1 (+ = trailing edge up), throttle 0..1."""

    left_elevon: float
    right_elevon: float
    throttle: float


SAFE = Demand(0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ActuatorMapping:
    input: str  # "pwm" | "normalized"
    left_elevon: ChannelMap
    right_elevon: ChannelMap
    throttle: ChannelMap
    pwm_valid_min: float = 800.0
    pwm_valid_max: float = 2200.0
    source: str = "<built-in>"

    @property
    def max_channel(self) -> int:
        return max(self.left_elevon.channel, self.right_elevon.channel, self.throttle.channel)

    def demand(self, values) -> Demand | None:
        """Channel values (a sequence indexed from 0 = channel 1) -> Demand, or None if invalid."""
        if len(values) < self.max_channel:
            return None
        raw = (values[self.left_elevon.channel - 1], values[self.right_elevon.channel - 1],
               values[self.throttle.channel - 1])
        if self.input == "pwm":
            for v in raw:
                if not (self.pwm_valid_min <= v <= self.pwm_valid_max):
                    return None
            left = _surface_from_pwm(raw[0], self.left_elevon)
            right = _surface_from_pwm(raw[1], self.right_elevon)
            th = (raw[2] - self.throttle.pwm_min) / (self.throttle.pwm_max - self.throttle.pwm_min)
        else:
            for v in raw:
                if not math.isfinite(v):
                    return None
            left, right, th = raw
        return Demand(_shape(left, self.left_elevon, -1.0), _shape(right, self.right_elevon, -1.0),
                      _shape(th, self.throttle, 0.0))


def _surface_from_pwm(pwm: float, ch: ChannelMap) -> float:
    # Piecewise about trim, so an off-centre trim still spans -1..1 (ArduPilot SERVOn_MIN/TRIM/MAX).
    if pwm >= ch.pwm_trim:
        return (pwm - ch.pwm_trim) / (ch.pwm_max - ch.pwm_trim)
    return (pwm - ch.pwm_trim) / (ch.pwm_trim - ch.pwm_min)


def _shape(x: float, ch: ChannelMap, lo: float) -> float:
    v = x * ch.scale + ch.offset
    if ch.reversed:
        v = -v if lo < 0 else 1.0 - v
    return min(max(v, lo), 1.0)


def _channel(data, where: str) -> ChannelMap:
    if not isinstance(data, dict):
        raise UserError(f"{where}: must be a mapping like {{channel: 1}}, got {data!r}")
    unknown = set(data) - _CHANNEL_KEYS
    if unknown:
        raise UserError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}; allowed: {', '.join(sorted(_CHANNEL_KEYS))}")
    ch = data.get("channel")
    if isinstance(ch, bool) or not isinstance(ch, int) or not 1 <= ch <= 32:
        raise UserError(f"{where}.channel: must be an integer 1..32, got {ch!r}")
    kw = {"channel": ch}
    if "reversed" in data:
        if not isinstance(data["reversed"], bool):
            raise UserError(f"{where}.reversed: must be true or false, got {data['reversed']!r}")
        kw["reversed"] = data["reversed"]
    for key in ("scale", "offset", "pwm_min", "pwm_trim", "pwm_max"):
        if key in data:
            v = data[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise UserError(f"{where}.{key}: must be a finite number, got {v!r}")
            kw[key] = float(v)
    m = ChannelMap(**kw)
    if not m.pwm_min < m.pwm_trim < m.pwm_max:
        raise UserError(f"{where}: needs pwm_min < pwm_trim < pwm_max, got {m.pwm_min:g}, {m.pwm_trim:g}, {m.pwm_max:g}")
    return m


def parse_mapping(data, source: str = "<mapping>") -> ActuatorMapping:
    """Validate a mapping document (already YAML-decoded); errors name the file and key."""
    if not isinstance(data, dict):
        raise UserError(f"{source}: must be a mapping with 'input' and 'outputs'")
    unknown = set(data) - {"input", "outputs", "pwm_valid_min", "pwm_valid_max"}
    if unknown:
        raise UserError(f"{source}: unknown key(s) {', '.join(sorted(unknown))}")
    kind = data.get("input")
    if kind not in ("pwm", "normalized"):
        raise UserError(f"{source}: input: must be 'pwm' or 'normalized', got {kind!r}")
    outs = data.get("outputs")
    if not isinstance(outs, dict):
        raise UserError(f"{source}: outputs: must map {', '.join(OUTPUTS)} to channels")
    missing = [k for k in OUTPUTS if k not in outs]
    extra = sorted(set(outs) - set(OUTPUTS))
    if missing or extra:
        raise UserError(f"{source}: outputs: needs exactly {', '.join(OUTPUTS)}"
                        + (f"; missing {', '.join(missing)}" if missing else "")
                        + (f"; unknown {', '.join(extra)}" if extra else ""))
    chans = {k: _channel(outs[k], f"{source}: outputs.{k}") for k in OUTPUTS}
    used = [c.channel for c in chans.values()]
    if len(set(used)) != len(used):
        raise UserError(f"{source}: outputs: two outputs share one channel ({used})")
    kw = {}
    for key in ("pwm_valid_min", "pwm_valid_max"):
        if key in data:
            v = data[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise UserError(f"{source}: {key}: must be a number, got {v!r}")
            kw[key] = float(v)
    return ActuatorMapping(kind, chans["left_elevon"], chans["right_elevon"], chans["throttle"], source=source, **kw)


def load_mapping(path: str | Path) -> ActuatorMapping:
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise UserError(f"mapping file {path} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"cannot read mapping file {path}: {exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f", line {mark.line + 1}" if mark is not None else ""
        raise UserError(f"mapping file {path}{line}: not valid YAML ({getattr(exc, 'problem', exc)})") from None
    return parse_mapping(data, str(path))


def default_mapping(firmware: str) -> ActuatorMapping:
    """The shipped mapping for 'px4' or 'ardupilot' (aircraft/ebee/hil/<firmware>_mapping.yaml)."""
    return load_mapping(AIRCRAFT_HIL_DIR / f"{firmware}_mapping.yaml")
