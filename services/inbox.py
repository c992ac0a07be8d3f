"""Hand-over of the newest message of a stream from Zenoh's threads to a service loop,
and the weights inbox every acting process (simulator, evaluator) uses.

Zenoh callbacks decode and ``offer``; the service's own thread ``take``s between steps,
so weights are loaded into a policy only between two actions, never inside a callback.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

import numpy as np
import zenoh

from agents.common.weights import WeightsError
from protocol.errors import ProtocolError
from protocol.messages import Weights
from protocol.streams import get_latest
from services.runtime import Rejects, decode_or_count, reject_reason


class Latest:
    """The newest decoded message of one stream, handed from Zenoh's thread to the loop."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.cond = threading.Condition(self._lock)
        self.value: Any = None
        self.fresh = False

    def offer(self, msg: Any, newer: bool) -> None:
        with self.cond:
            if newer:
                self.value, self.fresh = msg, True
                self.cond.notify_all()

    def take(self) -> Any:
        with self._lock:
            value, self.fresh = (self.value if self.fresh else None), False
            return value


class WeightsInbox:
    """Accepts Weights newer than what the simulator holds; refuses and counts the rest.

    Shared by the simulator and the evaluator.
    """

    def __init__(self, log: logging.Logger, limits: Any) -> None:
        self.limits = limits
        self.rejects = Rejects(log, "weights")
        self.latest = Latest()
        self.version = 0
        self.update_count = 0

    def on_sample(self, sample: zenoh.Sample) -> None:
        msg = decode_or_count(sample, Weights, self.limits, self.rejects)
        if msg is not None:
            self.offer(msg)

    def offer(self, msg: Weights) -> None:
        with self.latest.cond:
            newest = self.latest.value.version if self.latest.value is not None else self.version
        known = max(newest, self.version)
        if msg.version > known:
            self.latest.offer(msg, True)
        elif msg.version < known:  # (equal: the same version again, e.g. a latest reply)
            self.rejects.count("stale", f"version {msg.version} < newest {known}")

    def fetch(self, session: zenoh.Session, key: str, timeout_s: float) -> None:
        """``get`` the latest weights (a reply that does not decode is refused)."""
        try:
            msg = get_latest(session, key, Weights, timeout_s=timeout_s, limits=self.limits)
        except ProtocolError as e:
            self.rejects.count(reject_reason(e), e)
            return
        if msg is not None:
            self.offer(msg)

    def load_into(self, policy: Any) -> Weights | None:
        """Load the newest pending weights into ``policy``; None if none (or refused)."""
        msg = self.latest.take()
        if msg is None or msg.version <= self.version:
            return None
        # decoded arrays are read-only views of the message; torch wants writable ones
        arrays = {k: a if a.flags.writeable else np.array(a) for k, a in msg.arrays.items()}
        try:
            policy.load_weights(arrays)
        except WeightsError as e:
            self.rejects.count("arrays", e)
            return None
        self.version, self.update_count = int(msg.version), int(msg.update_count)
        return msg
