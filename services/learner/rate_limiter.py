"""Updates per inserted transition, Reverb style (a sample-to-insert ratio limiter).

The thesis does one update per environment step (Algorithms 4.1 and 5.1). With many
simulators and one learner that ratio U must be *enforced*: left alone, fast simulators
would flood replay with experience the learner never learns from, and slow ones would
let the learner overfit a small replay. Once replay holds ``min_size`` transitions:

* the learner may do its next update while ``updates < U · (inserts − min_size)``
  (plus ``tolerance`` updates), otherwise it waits for experience;
* it grants simulators credit up to ``insert_limit = min_size + ⌊updates / U⌋ + slack``
  (sent in ``LearnerStatus``, PROTOCOL.md §Back-pressure), so they stop stepping when
  they are ahead.

Hence ``U · (inserts − min_size − slack − overshoot) ≤ updates ≤ U · (inserts −
min_size) + tolerance``, where the overshoot is below one message per simulator: the
achieved U converges to U, within (slack + overshoot)/(inserts − min_size) relative.

Counts here are since this replay started filling (not the learner's lifetime totals):
a learner restarted without its replay must fill ``min_size`` again before it learns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class RateLimiter:
    updates_per_insert: float = 1.0
    min_size: int = 1000
    slack: int = 64
    tolerance: float = 0.0
    inserts: int = 0
    updates: int = 0

    def __post_init__(self) -> None:
        if not (self.updates_per_insert > 0 and math.isfinite(self.updates_per_insert)):
            raise ValueError(f"updates_per_insert must be > 0, got {self.updates_per_insert}")
        if self.min_size < 0 or self.slack < 0 or self.tolerance < 0:
            raise ValueError("min_size, slack and tolerance must be >= 0")

    def inserted(self, n: int) -> None:
        self.inserts += int(n)

    def updated(self, n: int = 1) -> None:
        self.updates += int(n)

    def may_update(self) -> bool:
        """Whether one more update keeps updates ≤ U · (inserts − min_size) + tolerance."""
        if self.inserts < self.min_size:
            return False
        return self.updates + 1 <= self.updates_per_insert * (self.inserts - self.min_size) + (
            self.tolerance
        )

    @property
    def insert_limit(self) -> int:
        """Total inserts the learner is willing to have received (the simulators' credit)."""
        return self.min_size + math.floor(self.updates / self.updates_per_insert) + self.slack

    @property
    def achieved(self) -> float | None:
        """updates / (inserts − min_size), None before replay is warm."""
        if self.inserts <= self.min_size:
            return None
        return self.updates / (self.inserts - self.min_size)

    def state(self) -> dict[str, int]:
        return {"inserts": self.inserts, "updates": self.updates}

    def load_state(self, state: dict[str, int]) -> None:
        self.inserts, self.updates = int(state["inserts"]), int(state["updates"])
