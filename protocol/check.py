"""``hddpg protocol check``: validate everything a running system sends against the spec.

A conformance test for anyone who writes their own simulator (or dashboard)::

    hddpg protocol check --run exp1 --duration 20 --expect experience
        # a client of tcp/127.0.0.1:7447 unless --zenoh-* says otherwise

For N seconds it decodes every sample under ``hddpg/v1/<run>/**`` and checks, beyond
the schema: that a key names a known stream and the encoding is that stream's; that a
batch's ``sim`` is its key's; that sequence numbers have no gaps; that transitions only
refer to frames that were sent; that weights and control versions rise; and it queries
the ``latest`` queryables once. It prints a table of counts and the first errors and
exits 1 if anything was wrong, or if nothing (or no ``--expect``ed stream) was seen.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field

import numpy as np
import zenoh
from rich.console import Console
from rich.table import Table

from protocol import codec
from protocol.errors import ProtocolError
from protocol.keys import Keys, parse_key
from protocol.limits import DEFAULT_LIMITS, Limits
from protocol.messages import (
    EvalResult,
    ExperienceBatch,
    ExplorationControl,
    Message,
    Metrics,
    Weights,
)
from protocol.reassembly import SequenceTracker
from protocol.session import (
    add_session_arguments,
    open_session,
    or_local_router,
    session_config_from_args,
)
from protocol.streams import STREAMS
from protocol.tap import Tap, TapItem, check_count_and_duration


@dataclass
class StreamCounts:
    messages: int = 0
    valid: int = 0
    invalid: int = 0
    lost: int = 0


@dataclass
class Checker:
    """Feeds on received samples of one run and records every violation it finds."""

    keys: Keys
    limits: Limits = DEFAULT_LIMITS
    max_errors: int = 20
    frame_window: int = 100_000
    """Frame ids remembered per simulator (ids only, no pixels)."""
    counts: defaultdict[str, StreamCounts] = field(
        default_factory=lambda: defaultdict(StreamCounts)
    )
    errors: list[str] = field(default_factory=list)
    error_count: int = 0
    alive: Counter[str] = field(default_factory=Counter)

    def __post_init__(self) -> None:
        self._sent: dict[tuple[str, int], set[int]] = {}
        self._sequences = SequenceTracker(max_sources=None)
        self._first_frame: dict[tuple[str, int], int] = {}
        self._versions: dict[str, int] = {}

    def error(self, where: str, text: str) -> None:
        self.error_count += 1
        if len(self.errors) < self.max_errors:
            self.errors.append(f"{where}: {text}")

    def feed(self, item: TapItem) -> None:
        """Check one received sample (data or liveliness)."""
        try:
            parsed = parse_key(item.key)
        except ProtocolError as e:
            self.counts["(unknown key)"].messages += 1
            self.counts["(unknown key)"].invalid += 1
            self.error(item.key, str(e))
            return
        if parsed.run_id != self.keys.run_id:
            self.error(item.key, f"key of run {parsed.run_id!r}, not {self.keys.run_id!r}")
            return
        if item.liveliness or parsed.stream == "alive":
            if not item.liveliness:
                self.error(item.key, "alive/ keys carry liveliness tokens, not puts")
            elif item.kind == "join":
                self.alive[f"{parsed.names['service']}/{parsed.names['instance']}"] += 1
            return
        counts = self.counts[parsed.stream]
        counts.messages += 1
        if item.kind != "put":
            counts.invalid += 1
            self.error(item.key, "a delete; the protocol only puts")
            return
        if parsed.stream.endswith("_latest"):
            counts.invalid += 1
            self.error(item.key, "a put on a .../latest key: those are answered by queryables")
            return
        try:
            msg = self._decode(parsed.stream, item)
            self._check_semantics(parsed.stream, parsed.names, msg, counts)
        except ProtocolError as e:
            counts.invalid += 1
            self.error(item.key, str(e))
            return
        counts.valid += 1

    def _decode(self, stream: str, item: TapItem) -> Message:
        cls = STREAMS[stream].message
        want = codec.encoding_of(cls)
        if item.encoding != want:
            raise ProtocolError("encoding", repr(want), repr(item.encoding)[:120])
        return codec.decode(cls, item.payload, self.limits)

    def _check_semantics(
        self, stream: str, names: dict[str, str], msg: Message, counts: StreamCounts
    ) -> None:
        if isinstance(msg, ExperienceBatch):
            self._check_experience(names["sim"], msg, counts)
        elif isinstance(msg, Weights | ExplorationControl):
            last = self._versions.get(stream)
            if last is not None and msg.version <= last:
                raise ProtocolError(
                    f"{type(msg).__name__}.version",
                    f"a version > {last} (strictly rising)",
                    str(msg.version),
                )
            self._versions[stream] = msg.version
        elif isinstance(msg, Metrics):
            if (msg.service, msg.instance) != (names["service"], names["instance"]):
                raise ProtocolError(
                    "Metrics.service/instance",
                    f"{names['service']}/{names['instance']} as in the key",
                    f"{msg.service}/{msg.instance}",
                )
            if msg.run != self.keys.run_id:
                raise ProtocolError("Metrics.run", repr(self.keys.run_id), repr(msg.run))
        elif (
            isinstance(msg, EvalResult)
            and msg.evaluator is not None
            and msg.evaluator != names["evaluator"]
        ):
            raise ProtocolError(
                "EvalResult.evaluator", repr(names["evaluator"]), repr(msg.evaluator)
            )

    def _check_experience(self, sim: str, batch: ExperienceBatch, counts: StreamCounts) -> None:
        if batch.sim != sim:
            raise ProtocolError("ExperienceBatch.sim", f"{sim!r} as in the key", repr(batch.sim))
        source = (batch.sim, int(batch.incarnation))
        if self._sequences.repeats(source, batch.seq):
            raise ProtocolError(
                "ExperienceBatch.seq",
                f"{self._sequences.expected(source)} (next in sequence)",
                f"{batch.seq} (a repeat)",
            )
        lost = self._sequences.advance(source, batch.seq)
        if lost:
            counts.lost += lost
            self.error(f"experience/{sim}", f"{lost} message(s) lost before seq {batch.seq}")
        sent = self._sent.setdefault(source, set())
        if len(batch.frame_ids):
            self._first_frame.setdefault(source, int(batch.frame_ids[0]))
            sent.update(batch.frame_ids.tolist())
            newest = int(batch.frame_ids[-1])
            if len(sent) > 2 * self.frame_window:  # forget old ids: memory stays bounded
                sent.difference_update([i for i in sent if i < newest - self.frame_window])
        first = self._first_frame.get(source)
        if len(batch) and batch.frame_stack and first is not None:
            newest = max(sent) if sent else -1
            for frame_id in np.unique(np.concatenate([batch.stack, batch.next_stack])).tolist():
                # frames sent before the check started are unknown, not missing
                recent = frame_id >= max(first, newest - self.frame_window)
                if recent and frame_id not in sent:
                    raise ProtocolError(
                        "ExperienceBatch.stack",
                        "ids of frames sent in this or an earlier batch",
                        f"frame {frame_id} never sent",
                    )

    def check_latest(self, session: zenoh.Session, timeout_s: float = 2.0) -> None:
        """Query both ``latest`` queryables once; a reply must decode (silence is fine)."""
        for stream, key in (("weights_latest", self.keys.weights_latest),
                            ("control_latest", self.keys.control_latest)):  # fmt: skip
            cls = STREAMS[stream].message
            for reply in session.get(key, timeout=timeout_s):
                counts = self.counts[stream]
                counts.messages += 1
                sample = reply.ok
                if sample is None:
                    counts.invalid += 1
                    self.error(key, "the queryable answered with an error")
                    continue
                try:
                    if str(sample.encoding) != codec.encoding_of(cls):
                        raise ProtocolError(
                            "encoding", repr(codec.encoding_of(cls)), repr(str(sample.encoding))
                        )
                    codec.decode(cls, sample.payload.to_bytes(), self.limits)
                except ProtocolError as e:
                    counts.invalid += 1
                    self.error(key, str(e))
                    continue
                counts.valid += 1

    def ok(self, expect: tuple[str, ...] = ()) -> bool:
        seen = {s for s, c in self.counts.items() if c.valid}
        return self.error_count == 0 and bool(self.counts or self.alive) and set(expect) <= seen

    def table(self) -> Table:
        t = Table(title=f"protocol check of run {self.keys.run_id}")
        for col in ("stream", "messages", "valid", "invalid", "lost"):
            t.add_column(col, justify="left" if col == "stream" else "right")
        for stream in sorted(self.counts):
            c = self.counts[stream]
            t.add_row(stream, str(c.messages), str(c.valid), str(c.invalid), str(c.lost))
        for who, n in sorted(self.alive.items()):
            t.add_row(f"alive {who}", str(n), str(n), "0", "")
        return t


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hddpg protocol check",
        description="Validate everything seen on a run's keys against the protocol for N seconds.",
    )
    parser.add_argument("--run", required=True, help="run id to check")
    parser.add_argument("--duration", type=float, default=10.0, help="seconds to listen (10)")
    parser.add_argument(
        "--count", type=int, default=None, help="stop sooner, after N messages (not tokens)"
    )
    parser.add_argument(
        "--expect",
        action="append",
        default=[],
        choices=sorted(STREAMS),
        help="fail unless at least one valid message of this stream is seen (repeatable)",
    )
    parser.add_argument("--max-errors", type=int, default=20, help="errors to print (20)")
    add_session_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    check_count_and_duration(args.count, None)
    keys = Keys(args.run)
    checker = Checker(keys, max_errors=args.max_errors)
    session = open_session(or_local_router(session_config_from_args(args)))
    console = Console()
    try:
        with Tap(session, keys.everything, alive_expr=keys.all_alive) as tap:
            checker.check_latest(session, timeout_s=min(2.0, args.duration))
            deadline = time.monotonic() + args.duration
            seen = 0
            while (left := deadline - time.monotonic()) > 0 and seen != args.count:
                item = tap.get(min(left, 0.5))
                if item is not None:
                    checker.feed(item)
                    seen += not item.liveliness
            while (item := tap.get(0)) is not None:
                checker.feed(item)
            dropped = tap.dropped
    finally:
        session.close()
    console.print(checker.table())
    if dropped:
        console.print(f"[yellow]{dropped} samples dropped by the checker itself (too slow)[/]")
    for line in checker.errors:
        console.print(f"[red]error[/] {line}", highlight=False)
    if checker.error_count > len(checker.errors):
        console.print(f"... and {checker.error_count - len(checker.errors)} more errors")
    if not checker.counts and not checker.alive:
        console.print(f"[red]nothing seen on {keys.everything} in {args.duration:g} s[/]")
    missing = [s for s in args.expect if not checker.counts.get(s, StreamCounts()).valid]
    if missing:
        console.print(f"[red]no valid message seen on: {', '.join(missing)}[/]")
    good = checker.ok(tuple(args.expect))
    console.print("[green]OK[/]" if good else "[red]FAILED[/]")
    return 0 if good else 1


if __name__ == "__main__":
    from hddpg.entry import run_entry

    raise SystemExit(run_entry(main))
