"""Faults the lab does to its links, on a schedule relative to the measurement window.

A fault is written ``KIND[:TARGET]@START+DURATION[/PERIOD]`` (seconds):

- ``partition:sim0@10+30`` — sim0's link cut 10 s into the window, healed 30 s later;
- ``flap:sim1@5+60/3`` — sim1's link down 3 s, up 3 s, ... for 60 s, then left up;
- ``router-cut@10+20`` — every link of the router cut at once (the router's machine
  leaves the network), restored 20 s later.

Each fault is a bounded list of (time, action) steps, so a schedule always ends.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from hddpg.errors import ConfigError

KINDS = ("partition", "flap", "router-cut")
_SPEC = re.compile(
    r"^(?P<kind>[a-z-]+)(?::(?P<target>[A-Za-z0-9_.-]+))?"
    r"@(?P<start>\d+(?:\.\d+)?)\+(?P<duration>\d+(?:\.\d+)?)(?:/(?P<period>\d+(?:\.\d+)?))?$"
)
MAX_STEPS = 1000


@dataclass(frozen=True)
class Fault:
    kind: str
    target: str | None
    start_s: float
    duration_s: float
    period_s: float | None = None

    @property
    def spec(self) -> str:
        target = f":{self.target}" if self.target else ""
        period = f"/{self.period_s:g}" if self.period_s else ""
        return f"{self.kind}{target}@{self.start_s:g}+{self.duration_s:g}{period}"

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def steps(self) -> list[tuple[float, str]]:
        """(seconds into the window, ``cut`` or ``heal``), in order, ending healed."""
        if self.kind != "flap":
            return [(self.start_s, "cut"), (self.end_s, "heal")]
        assert self.period_s is not None
        steps, t, action = [], self.start_s, "cut"
        while t < self.end_s:
            steps.append((t, action))
            action = "heal" if action == "cut" else "cut"
            t += self.period_s
        if steps[-1][1] == "cut":
            steps.append((self.end_s, "heal"))
        return steps


def parse_fault(text: str, roles: list[str]) -> Fault:
    """One fault from its spec; ``ConfigError`` naming what is wrong with it."""
    m = _SPEC.match(text.strip())
    if m is None:
        raise ConfigError(
            f"fault {text!r}: expected KIND[:TARGET]@START+DURATION[/PERIOD], "
            "e.g. partition:sim0@10+30, flap:sim1@5+60/3, router-cut@10+20"
        )
    kind, target = m["kind"], m["target"]
    period = float(m["period"]) if m["period"] else None
    fault = Fault(kind, target, float(m["start"]), float(m["duration"]), period)
    if kind not in KINDS:
        raise ConfigError(f"fault {text!r}: kind {kind!r} is not one of {', '.join(KINDS)}")
    if kind == "router-cut":
        if target is not None:
            raise ConfigError(f"fault {text!r}: router-cut takes no target")
    elif target not in roles:
        raise ConfigError(f"fault {text!r}: target {target!r} is not one of {', '.join(roles)}")
    if fault.duration_s <= 0:
        raise ConfigError(f"fault {text!r}: the duration must be positive")
    if kind == "flap":
        if not period or period <= 0:
            raise ConfigError(f"fault {text!r}: a flap needs /PERIOD seconds > 0")
        if fault.duration_s / period > MAX_STEPS:
            raise ConfigError(f"fault {text!r}: more than {MAX_STEPS} flaps")
    elif period is not None:
        raise ConfigError(f"fault {text!r}: only flap takes /PERIOD")
    return fault
