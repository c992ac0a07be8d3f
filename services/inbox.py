"""Hand-over of the newest message of a stream from Zenoh's threads to a service loop,
and the weights inbox every acting process (simulator, evaluator) uses.

Zenoh callbacks decode and ``offer``; the service's own thread ``take``s between steps,
so weights are loaded into a policy only between two actions, never inside a callback.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import zenoh

from agents.common.weights import network_shapes, weights_misfit
from protocol.errors import ProtocolError
from protocol.messages import Weights
from protocol.streams import get_latest
from services.runtime import Rejects, decode_or_count, reject_reason

WEIGHTS_GET_TIMEOUT_S = 30.0
"""How long one ``get`` of ``weights/latest`` may take: a 4.3 MB reply over a 10 Mbit/s
link takes 3.4 s, and a get that gives up too soon leaves its reply filling the link for
nothing (with 2 s, simulators behind 10 Mbit/s never got their first weights). A get
with nobody to answer returns at once, so the common case never waits this long."""


class Latest:
    """The newest decoded message of one stream, handed from Zenoh's thread to the loop."""

    def __init__(self) -> None:
        self._lock = threading.RLock()  # re-entrant: ``offer`` may be called under ``cond``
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


class DeliveryWindow:
    """How long accepted Weights took from the learner's publication (its ``time_s``) to
    being decoded here, since the last ``take``: the gauges ``weights_delivery_s_mean``
    and ``_max``. Across machines this trusts their clocks to agree (NTP); in one host's
    network lab they are one clock."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.total = 0
        """Weights accepted in this process's life (the ``weights_received`` counter)."""
        self._sum, self._max, self._n = 0.0, 0.0, 0

    def note(self, published_s: float | None) -> None:
        with self._lock:
            self.total += 1
            if published_s is not None:
                d = max(0.0, time.time() - published_s)
                self._sum, self._max, self._n = self._sum + d, max(self._max, d), self._n + 1

    def take(self) -> dict[str, float | None]:
        with self._lock:
            out = {
                "weights_delivery_s_mean": self._sum / self._n if self._n else None,
                "weights_delivery_s_max": self._max if self._n else None,
            }
            self._sum, self._max, self._n = 0.0, 0.0, 0
        return out


def weights_shapes(policy: Any) -> dict[str, tuple[int, ...]]:
    """The name and shape of every acting weights array ``policy`` loads."""
    return network_shapes(policy.network)


class WeightsInbox:
    """Accepts Weights newer than what the process holds and that fit its policy;
    refuses and counts the rest by reason (one log line each, throttled).

    Shared by the simulator and the evaluator. Everything is judged on Zenoh's thread
    as the message arrives — bad checksum, encoding or values (the decoder), arrays that
    do not fit ``shapes`` (``arrays``, by ``agents.common.weights.weights_misfit``), a
    version below the newest accepted (``stale``) — so every refused message is counted
    once, a refused message never moves the newest known version (a corrupt one cannot
    make the next genuine ones look stale), and ``load_into`` loads what was accepted
    without judging it again.
    """

    def __init__(
        self, log: logging.Logger, limits: Any, shapes: Mapping[str, tuple[int, ...]]
    ) -> None:
        self.limits = limits
        self.shapes = dict(shapes)
        self.rejects = Rejects(log, "weights")
        self.latest = Latest()
        self.version = 0
        self.update_count = 0
        self.checksum = 0
        """CRC-32 of the loaded weights (the message's ``checksum``)."""
        self.delivery = DeliveryWindow()
        self.refused_version = 0
        """The newest version refused for not fitting the policy: a repair does not fetch
        it again (it would be refused again, at its full size, over and over)."""

    def on_sample(self, sample: zenoh.Sample) -> None:
        msg = decode_or_count(sample, Weights, self.limits, self.rejects)
        if msg is not None:
            self.offer(msg)

    def offer(self, msg: Weights) -> None:
        """Accept or refuse a decoded (so checked: float32, finite) Weights message."""
        misfit = weights_misfit(self.shapes, msg.arrays)
        if misfit:
            self.rejects.count("arrays", f"version {msg.version}: {misfit}")
            self.refused_version = max(self.refused_version, int(msg.version))
            return
        with self.latest.cond:
            pending = self.latest.value if self.latest.fresh else None
            known = max(pending.version if pending is not None else 0, self.version)
            if msg.version < known:
                stale = True
            else:
                stale = False
                if msg.version > known:
                    self.delivery.note(msg.time_s)
                self.latest.offer(msg, msg.version > known)
        if stale:  # (equal: the same version again, e.g. a latest reply)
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
        """Load the newest pending weights into ``policy`` (a policy of ``shapes``: what
        ``offer`` accepted fits it); None if there are none."""
        msg = self.latest.take()
        if msg is None or msg.version <= self.version:
            return None
        # decoded arrays are read-only views of the message; torch wants writable float32
        # ones (compact weights travel as float16)
        arrays = {
            k: a if a.flags.writeable and a.dtype == np.float32 else np.array(a, np.float32)
            for k, a in msg.arrays.items()
        }
        policy.load_weights(arrays, checked=True)
        self.version, self.update_count = int(msg.version), int(msg.update_count)
        self.checksum = int(msg.checksum)
        return msg
