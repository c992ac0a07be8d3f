"""Listen to a key expression from outside the system (used by ``protocol show``/``check``).

Zenoh callbacks only copy the sample into a bounded queue (never blocking: a full queue
drops and counts), and the caller's thread does all decoding and printing.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass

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
