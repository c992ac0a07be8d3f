"""Listen to a key expression from outside the system (used by ``protocol show``/``check``,
``hddpg watch``, ``hddpg up`` and the benchmarks).

Zenoh callbacks only copy the sample into a bounded queue (never blocking: a full queue
drops and counts), and the caller's thread does all decoding and printing. ``Tap`` gives
every sample in turn; ``LatestMetrics`` keeps only the newest Metrics of each instance.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from dataclasses import dataclass
from typing import Any

import zenoh

from hddpg.errors import ConfigError


def check_count_and_duration(count: int | None, duration_s: float | None) -> None:
    """``--count`` and ``--duration`` of a listening tool: positive, or ``ConfigError``."""
    if count is not None and count < 1:
        raise ConfigError(f"--count: expected a positive number of messages, got {count}")
    if duration_s is not None and not duration_s > 0:
        raise ConfigError(f"--duration: expected a positive number of seconds, got {duration_s}")


@dataclass(frozen=True)
class TapItem:
    """One received sample: payload bytes and metadata, or a liveliness change."""

    received_s: float
    key: str
    encoding: str
    payload: bytes
    kind: str
    """"put" or "delete" for data; "join" or "leave" for liveliness tokens."""
    liveliness: bool = False


class Tap:
    """Subscribes to ``key_expr`` (and optionally to liveliness tokens under ``alive_expr``)."""

    def __init__(
        self,
        session: zenoh.Session,
        key_expr: str,
        *,
        alive_expr: str | None = None,
        maxsize: int = 10_000,
    ) -> None:
        self._queue: queue.Queue[TapItem] = queue.Queue(maxsize=maxsize)
        self._lock = threading.Lock()
        self.dropped = 0
        self._subscribers = [session.declare_subscriber(key_expr, self._on_sample)]
        if alive_expr is not None:
            self._subscribers.append(
                session.liveliness().declare_subscriber(alive_expr, self._on_alive, history=True)
            )

    def _push(self, item: TapItem) -> None:
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            with self._lock:
                self.dropped += 1

    def _on_sample(self, sample: zenoh.Sample) -> None:
        kind = "put" if sample.kind == zenoh.SampleKind.PUT else "delete"
        self._push(
            TapItem(
                time.time(),
                str(sample.key_expr),
                str(sample.encoding),
                sample.payload.to_bytes(),
                kind,
            )
        )

    def _on_alive(self, sample: zenoh.Sample) -> None:
        kind = "join" if sample.kind == zenoh.SampleKind.PUT else "leave"
        self._push(TapItem(time.time(), str(sample.key_expr), "", b"", kind, liveliness=True))

    def get(self, timeout_s: float) -> TapItem | None:
        """The next item, or None after ``timeout_s`` without one."""
        try:
            return self._queue.get(timeout=max(timeout_s, 0.0))
        except queue.Empty:
            return None

    def close(self) -> None:
        for sub in self._subscribers:
            sub.undeclare()
        self._subscribers.clear()

    def __enter__(self) -> Tap:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


class LatestMetrics:
    """The newest Metrics JSON object of every service instance heard on ``key_expr``
    (``Keys.all_metrics``), by ``"<service>/<instance>"``: a ``Tap`` read on the caller's
    thread whenever it asks. A payload that is not a Metrics JSON object is skipped."""

    def __init__(self, session: zenoh.Session, key_expr: str, *, maxsize: int = 10_000) -> None:
        self.tap = Tap(session, key_expr, maxsize=maxsize)
        self.latest: dict[str, dict[str, Any]] = {}

    def poll(self) -> None:
        """Take every sample received so far."""
        while (item := self.tap.get(0.0)) is not None:
            if item.kind != "put":
                continue
            try:
                m = json.loads(item.payload)
            except (ValueError, UnicodeDecodeError):
                continue
            if isinstance(m, dict) and "service" in m and "instance" in m:
                self.latest[f"{m['service']}/{m['instance']}"] = m

    def get(self, name: str) -> dict[str, Any] | None:
        """The newest Metrics of ``name`` (``"learner/0"``), None if none came yet."""
        self.poll()
        return self.latest.get(name)

    def close(self) -> None:
        self.tap.close()

    def __enter__(self) -> LatestMetrics:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
