"""Each stream's message type and Zenoh QoS, and the few helpers every service needs.

The QoS choices and why are in PROTOCOL.md §Streams; this table is the one place in
code that states them, so a publisher made with ``declare_publisher`` always matches
the spec. Helpers never block inside a Zenoh callback: the "latest" queryables reply
from bytes kept under a lock, nothing more.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any, TypeVar

import zenoh

from protocol import codec
from protocol.errors import ProtocolError
from protocol.keys import Keys, parse_key
from protocol.limits import DEFAULT_LIMITS, Limits
from protocol.messages import (
    EvalResult,
    ExperienceBatch,
    ExplorationControl,
    LearnerStatus,
    Message,
    Metrics,
    Weights,
)

M = TypeVar("M", bound=Message)
CC, P = zenoh.CongestionControl, zenoh.Priority


@dataclass(frozen=True)
class Stream:
    """A stream of PROTOCOL.md §Streams: its message type and how it is published."""

    name: str
    message: type[Message]
    congestion_control: zenoh.CongestionControl
    priority: zenoh.Priority
    express: bool
    publisher: str
    subscribers: str


STREAMS: dict[str, Stream] = {
    s.name: s
    for s in (
        Stream("experience", ExperienceBatch, CC.BLOCK, P.DATA, False, "sim", "learner"),
        Stream("weights", Weights, CC.DROP, P.DATA_HIGH, False, "learner", "sim, evaluator"),
        Stream(
            "weights_latest", Weights, CC.BLOCK, P.DATA_HIGH, False, "learner (reply)", "any (get)"
        ),
        Stream("status", LearnerStatus, CC.DROP, P.INTERACTIVE_HIGH, True, "learner", "sim"),
        Stream("control", ExplorationControl, CC.DROP, P.INTERACTIVE_HIGH, True, "learner", "sim"),
        Stream(
            "control_latest",
            ExplorationControl,
            CC.BLOCK,
            P.INTERACTIVE_HIGH,
            True,
            "learner (reply)",
            "any (get)",
        ),
        Stream("eval", EvalResult, CC.BLOCK, P.DATA, False, "evaluator", "learner, people"),
        Stream("metrics", Metrics, CC.DROP, P.DATA_LOW, False, "every service", "people"),
    )
}


def zenoh_encoding(cls: type[Message] | Message) -> zenoh.Encoding:
    """The Zenoh encoding of a message type, carrying the schema and its version."""
    return zenoh.Encoding(codec.encoding_of(cls))


def declare_publisher(session: zenoh.Session, stream: str, key: str) -> zenoh.Publisher:
    """A publisher on ``key`` with the encoding and QoS that PROTOCOL.md gives ``stream``."""
    s = STREAMS[stream]
    return session.declare_publisher(
        key,
        encoding=zenoh_encoding(s.message),
        congestion_control=s.congestion_control,
        priority=s.priority,
        express=s.express,
    )


def has_subscribers(publisher: zenoh.Publisher) -> bool:
    """Whether a subscriber matching ``publisher`` is known yet.

    A put made before a new subscription has propagated is not delivered to it; wait for
    this before a first put that must arrive. (``Publisher.matching_status`` is a
    ``MatchingStatus`` object, always truthy; its ``.matching`` is the answer.)
    """
    status: Any = publisher.matching_status  # (zenoh's stub says bool)
    return bool(status.matching)


def decode_sample(sample: zenoh.Sample, limits: Limits = DEFAULT_LIMITS) -> Message:
    """Decode a received sample by its key, checking that its encoding is the stream's."""
    stream = STREAMS.get(parse_key(str(sample.key_expr)).stream)
    if stream is None:
        raise ProtocolError("key", "a key that carries messages", str(sample.key_expr))
    want = codec.encoding_of(stream.message)
    if str(sample.encoding) != want:
        raise ProtocolError("encoding", repr(want), repr(str(sample.encoding))[:120])
    return codec.decode(stream.message, sample.payload.to_bytes(), limits)


class LatchedPublisher:
    """Publishes a stream and answers ``<key>/latest`` queries with the last value sent.

    Used for weights and exploration control, so a process that starts late gets the
    current value at once with ``get_latest`` instead of waiting for the next put.
    """

    def __init__(self, session: zenoh.Session, keys: Keys, stream: str) -> None:
        if stream not in ("weights", "control"):
            raise ValueError(f"only weights and control are latched, not {stream!r}")
        self.key = keys.weights if stream == "weights" else keys.control
        self.latest_key = f"{self.key}/latest"
        self._encoding = zenoh_encoding(STREAMS[stream].message)
        self._publisher = declare_publisher(session, stream, self.key)
        self._lock = threading.Lock()
        self._latest: bytes | None = None
        self._queryable = session.declare_queryable(self.latest_key, self._reply)

    def put(self, msg: Message) -> bytes:
        """Encode, remember and publish ``msg``; returns its bytes."""
        data = codec.encode(msg)
        with self._lock:
            self._latest = data
        self._publisher.put(data)
        return data

    def republish(self) -> bool:
        """Put the last value again (the same bytes, so the same version): on a DROP
        stream this repairs a put a congested or cut link dropped. False if none yet."""
        with self._lock:
            data = self._latest
        if data is None:
            return False
        self._publisher.put(data)
        return True

    @property
    def has_subscribers(self) -> bool:
        return has_subscribers(self._publisher)

    def _reply(self, query: zenoh.Query) -> None:
        with self._lock:
            data = self._latest
        if data is not None:
            query.reply(self.latest_key, data, encoding=self._encoding)

    def undeclare(self) -> None:
        self._queryable.undeclare()
        self._publisher.undeclare()


def get_latest(
    session: zenoh.Session,
    key: str,
    cls: type[M],
    *,
    timeout_s: float = 5.0,
    limits: Limits = DEFAULT_LIMITS,
) -> M | None:
    """Query a ``.../latest`` key; the newest valid reply, or None if nobody answers.

    A reply that does not decode raises ``ProtocolError``.
    """
    best: M | None = None
    for reply in session.get(key, timeout=timeout_s):
        sample = reply.ok
        if sample is None:
            continue
        msg = codec.decode(cls, sample.payload.to_bytes(), limits)
        version = getattr(msg, "version", 0)
        if best is None or version > getattr(best, "version", 0):
            best = msg
    return best


def declare_alive(
    session: zenoh.Session, keys: Keys, service: str, instance: str
) -> zenoh.LivelinessToken:
    """The liveliness token of a running service instance (undeclared when it stops)."""
    return session.liveliness().declare_token(keys.alive(service, instance))


def live_tokens(session: zenoh.Session, keys: Keys, timeout_s: float = 2.0) -> list[str]:
    """The liveliness tokens of ``keys``'s run that the router knows of now (their keys,
    sorted): empty when no process of the run is alive anywhere this session can see."""
    found = []
    for reply in session.liveliness().get(keys.all_alive, timeout=timeout_s):
        sample = reply.ok
        if sample is not None:
            found.append(str(sample.key_expr))
    return sorted(found)
