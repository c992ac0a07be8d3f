"""Simulator-side back-pressure from LearnerStatus (PROTOCOL.md §Back-pressure).

The learner keeps the thesis's ratio of updates to environment steps by granting
*credit*: ``LearnerStatus.insert_limit`` is the total number of transitions it is
willing to have received so far (a Reverb-style sample-to-insert rate limiter), and
``credit = insert_limit − transitions_inserted``. Between two status messages each of
the S alive simulators may send its fair share ``ceil(credit / S)``; so the fleet
overshoots the limit by less than S batches, whatever the number of simulators. A
status older than ``stale_after_s`` closes the gate: the learner is gone, and experience
sent now would be lost for learning.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from protocol.messages import LearnerStatus


class CreditGate:
    """Decides whether a simulator may publish its next batch.

    >>> gate = CreditGate(now=lambda: 0.0)
    >>> gate.may_send()
    False
    >>> gate.on_status(LearnerStatus(0, 0, 64, 0, False, 0), alive_sims=2)
    >>> gate.may_send(), gate.allowance
    (True, 32)
    >>> gate.sent(32); gate.may_send()
    False
    """

    def __init__(self, stale_after_s: float = 5.0, now: Callable[[], float] = time.monotonic):
        self.stale_after_s = stale_after_s
        self._now = now
        self.status: LearnerStatus | None = None
        self._status_at = -math.inf
        self._share = 0
        self._sent_since_status = 0

    def on_status(self, status: LearnerStatus, alive_sims: int = 1) -> None:
        """Take a new status; ``alive_sims`` counts the live ``alive/sim/*`` tokens (≥ 1)."""
        self.status = status
        self._status_at = self._now()
        self._share = math.ceil(status.credit / max(1, alive_sims))
        self._sent_since_status = 0

    @property
    def allowance(self) -> int:
        """Transitions this simulator may still send before the next status."""
        if self.status is None or self._now() - self._status_at > self.stale_after_s:
            return 0
        return max(0, self._share - self._sent_since_status)

    def may_send(self) -> bool:
        return self.allowance > 0

    def sent(self, transitions: int) -> None:
        """Account for a published batch of ``transitions``."""
        self._sent_since_status += transitions
