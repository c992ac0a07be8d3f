"""What every service process shares: its command line, stop signal, seeds, metrics, the
counting of refused messages, and its skeleton (``Service``: open the session, declare,
loop, close).

A service is started as ``python -m services.<name> --config FILE [--run ID]
[--instance NAME] [--zenoh-...]`` (or ``hddpg <name> ...``); ``hddpg up`` starts them
exactly so. The Zenoh session settings come from the experiment's ``[zenoh]`` table,
then ``HDDPG_ZENOH_*`` variables, then ``--zenoh-*`` options (protocol.session); when
none of them says how to connect, a service is a client of ``tcp/127.0.0.1:7447``.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import re
import signal
import threading
import time
import zlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
import zenoh

from hddpg.logs import check_log_level, setup_logging
from hddpg.metrics import Figures
from protocol.codec import encode
from protocol.errors import ProtocolError, SessionError
from protocol.keys import Keys, validate_name
from protocol.limits import Limits
from protocol.messages import Message, Metrics
from protocol.session import (
    SessionConfig,
    add_session_arguments,
    open_session,
    or_local_router,
    session_config_from_args,
)
from protocol.streams import declare_publisher, decode_sample
from runstore.folder import RunFolder
from runstore.lock import RunLock, lock_service, stop_with_parent
from services.config import Experiment, load_experiment

M = TypeVar("M", bound=Message)


def add_service_arguments(parser: argparse.ArgumentParser, *, default_instance: str) -> None:
    parser.add_argument("--config", required=True, metavar="FILE", help="experiment file (TOML)")
    parser.add_argument(
        "--run", default=None, metavar="ID", help="run id (default: [run].id of the config)"
    )
    parser.add_argument(
        "--runs-dir", default=None, metavar="DIR", help="folder of run folders (default [run].dir)"
    )
    parser.add_argument(
        "--instance", default=default_instance, help=f"instance name (default {default_instance})"
    )
    parser.add_argument("--log-level", default="INFO", help="logging level (default INFO)")
    add_session_arguments(parser)


@dataclass(frozen=True)
class ServiceContext:
    """A service's resolved start-up settings."""

    service: str
    instance: str
    experiment: Experiment
    keys: Keys
    folder: RunFolder
    session: SessionConfig
    options: Mapping[str, Any] = field(default_factory=dict)
    """The service's own command-line options (``service_main``'s ``add_arguments``)."""

    @property
    def run_id(self) -> str:
        return self.keys.run_id


def service_context(service: str, args: argparse.Namespace) -> ServiceContext:
    """Parse the experiment and names from ``args``; set up logging for the process."""
    exp = load_experiment(args.config)
    run_id = validate_name(args.run or exp.run.id, "--run")
    instance = validate_name(args.instance, "--instance")
    folder = RunFolder(Path(args.runs_dir or exp.run.dir), run_id)
    setup_logging(service, f"{run_id}/{instance}", level=check_log_level(args.log_level))
    session = or_local_router(session_config_from_args(args, exp.zenoh))
    return ServiceContext(
        service=service,
        instance=instance,
        experiment=exp,
        keys=Keys(run_id),
        folder=folder,
        session=session,
    )


class StopSignal:
    """SIGTERM and SIGINT set an event that every loop of the service checks."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: int | None = None

    def install(self) -> StopSignal:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, _frame: object) -> None:
        self.signal = signum
        self.event.set()

    def is_set(self) -> bool:
        return self.event.is_set()

    def set(self) -> None:
        self.event.set()

    def wait(self, timeout_s: float) -> bool:
        return self.event.wait(timeout_s)


def derive_seed(run_seed: int, *parts: str | int) -> int:
    """A 31-bit seed from the run seed and names/numbers, stable across processes and
    Python versions (CRC-32 of strings, not ``hash()``, which is salted per process)."""
    words = [int(run_seed)]
    for p in parts:
        words.append(zlib.crc32(p.encode()) if isinstance(p, str) else int(p) & 0xFFFFFFFF)
    return int(np.random.SeedSequence(words).generate_state(1)[0] & 0x7FFFFFFF)


_INDEX = re.compile(r"\[.*?\]")


def reject_reason(error: Exception) -> str:
    """A short, bounded reason name for a refused message: the field path without indices
    (``ExperienceBatch.rewards``), or the error's type."""
    if isinstance(error, ProtocolError):
        return _INDEX.sub("", error.field)[:64] or "protocol"
    return type(error).__name__[:64]


class Rejects:
    """Counts refused messages by reason (bounded: at most ``max_reasons`` names) and logs
    one line per refusal, throttled so a flood of bad input cannot flood the log."""

    def __init__(self, log: logging.Logger, what: str, max_reasons: int = 64) -> None:
        self.log, self.what, self.max_reasons = log, what, max_reasons
        self.counts: dict[str, int] = {}
        self._lock = threading.Lock()

    def count(self, reason: str, detail: object = "") -> None:
        with self._lock:
            if reason not in self.counts and len(self.counts) >= self.max_reasons:
                reason = "other"
            n = self.counts.get(reason, 0) + 1
            self.counts[reason] = n
        if n <= 3 or n % 1000 == 0:
            self.log.warning("refused %s (%s, #%d): %s", self.what, reason, n, detail)

    def total(self) -> int:
        with self._lock:
            return sum(self.counts.values())

    def as_counters(self, prefix: str) -> dict[str, int]:
        with self._lock:
            return {f"{prefix}.{k}": v for k, v in self.counts.items()}


def decode_or_count(
    sample: zenoh.Sample,
    cls: type[M],
    limits: Limits,
    rejects: Rejects,
    check: Callable[[M], None] | None = None,
) -> M | None:
    """Decode a received sample as ``cls`` (then ``check`` it); on any refusal count it
    by reason and return None. Never raises: bad input must not kill Zenoh's thread."""
    try:
        msg = decode_sample(sample, limits)
        if not isinstance(msg, cls):
            raise ProtocolError("schema", cls.SCHEMA, type(msg).__name__)
        if check is not None:
            check(msg)
    except ProtocolError as e:
        rejects.count(reject_reason(e), e)
        return None
    except Exception as e:
        rejects.count("internal", repr(e))
        return None
    return msg


def service_main(
    service: str,
    description: str,
    argv: list[str] | None,
    build: Callable[[ServiceContext, StopSignal], Service],
    *,
    default_instance: str = "0",
    lock_role: str | None = None,
    check: Callable[[ServiceContext], None] | None = None,
    add_arguments: Callable[[argparse.ArgumentParser], None] | None = None,
) -> int:
    """The ``main`` of ``python -m services.<service>``: arguments, signals, run.

    ``add_arguments`` adds the service's own options; they reach it as ``ctx.options``.
    ``check`` refuses what would fail once started (a device that is not there) before
    anything is written. A service that writes the run folder names its ``lock_role``
    (``runstore.lock``): it takes that lock, or finds its parent ``hddpg up`` holds it,
    before it makes the folder, and is refused in one line while another process holds
    it. A child of ``hddpg up`` stops when ``up`` dies."""
    parser = argparse.ArgumentParser(prog=f"hddpg {service}", description=description)
    add_service_arguments(parser, default_instance=default_instance)
    if add_arguments is not None:
        add_arguments(parser)
    args = parser.parse_args(argv)
    check_log_level(args.log_level)  # before anything starts
    stop = StopSignal().install()
    stop_with_parent(stop.set)
    ctx = replace(service_context(service, args), options=vars(args))
    if check is not None:
        check(ctx)
    lock: RunLock | None = None
    if lock_role is not None:
        lock = lock_service(
            ctx.folder, lock_role, service=service, endpoint=endpoint_of(ctx.session)
        )
        for note in lock.taken_over if lock is not None else ():
            logging.getLogger(service).warning("%s", note)
        ctx.folder.create(ctx.experiment.source)
    try:
        return int(build(ctx, stop).run())
    finally:
        if lock is not None:
            lock.release()


def endpoint_of(cfg: SessionConfig) -> str | None:
    """The Zenoh endpoint a service is reached through (what a refusal names)."""
    return next(iter(cfg.connect or cfg.listen), None)


OPEN_RETRY_S = (0.25, 2.0)
"""First and longest wait between two tries to open a service's session."""


def open_service_session(
    cfg: SessionConfig, stop: StopSignal, log: logging.Logger
) -> zenoh.Session | None:
    """Open the service's Zenoh session, retrying until it opens or ``stop`` is set
    (then None). A client whose router is not up yet (compose start order, a router
    restarting, a machine that joins early) thus waits for it instead of exiting;
    a bad configuration (``ConfigError``) is not retried."""
    wait_s, tries, since = OPEN_RETRY_S[0], 0, time.monotonic()
    while not stop.is_set():
        try:
            session = open_session(cfg)
        except SessionError as e:
            tries += 1
            if tries == 1 or tries % 30 == 0:
                log.warning("waiting for Zenoh (try %d, retrying): %s", tries, e)
            stop.wait(wait_s)
            wait_s = min(wait_s * 2, OPEN_RETRY_S[1])
            continue
        if tries:
            log.info("Zenoh session open after %d tries (%.1f s)", tries + 1,
                     time.monotonic() - since)  # fmt: skip
        return session
    return None


def close_session(session: zenoh.Session, declared: list[Any]) -> None:
    """Undeclare what a service declared (newest first), then close its session; a
    failing undeclare (the session already broken) does not stop the rest."""
    for d in reversed(declared):
        with contextlib.suppress(Exception):
            d.undeclare()
    session.close()


D = TypeVar("D")


class Declared:
    """What a service declared on its session (subscribers, publishers, liveliness
    tokens, ``Members``): ``keep(x)`` returns ``x``; ``Service.run`` undeclares them,
    newest first."""

    def __init__(self) -> None:
        self.items: list[Any] = []

    def keep(self, declared: D) -> D:
        self.items.append(declared)
        return declared


class Service(ABC):
    """The skeleton of every service process: open its session (retrying until the
    router is there, ``open_service_session``), ``declare`` its streams, run its
    ``loop``, undeclare and close (``close_session``), ``release`` what it holds.

    Each service states only what it declares, what its loop does and what it
    releases; ``run`` is what ``service_main`` calls (a test runs it on a thread)."""

    log: ClassVar[logging.Logger]

    def __init__(self, ctx: ServiceContext, stop: StopSignal) -> None:
        self.ctx, self.stop = ctx, stop

    @abstractmethod
    def declare(self, session: zenoh.Session, declared: Declared) -> None:
        """Declare the service's streams, each one ``declared.keep(...)`` for the close."""

    @abstractmethod
    def loop(self, session: zenoh.Session) -> None:
        """Work until ``self.stop`` is set, then take what is held (final publications)."""

    @abstractmethod
    def release(self) -> None:
        """Release what the service holds beside its session (env, TensorBoard files)."""

    def farewell(self) -> str:
        """The last log line."""
        return "stopped"

    def run(self) -> int:
        from agents.common.device import cpu_settings

        self.log.info("%s", cpu_settings())  # measured: a service that skipped configure_cpu
        session = open_service_session(self.ctx.session, self.stop, self.log)
        if session is None:
            self.release()
            self.log.info("stopped before its Zenoh session opened")
            return 0
        declared = Declared()
        try:
            self.declare(session, declared)
            self.loop(session)
        finally:
            close_session(session, declared.items)
            self.release()
        self.log.info("%s", self.farewell())
        return 0


class MetricsReporter:
    """Publishes a service's Metrics at most every ``period_s`` (DROP, DATA_LOW)."""

    def __init__(
        self, session: zenoh.Session, ctx: ServiceContext, period_s: float, now=time.monotonic
    ) -> None:
        self.ctx = ctx
        self.period_s = period_s
        self._now = now
        self._next = now()
        self.publisher = declare_publisher(
            session, "metrics", ctx.keys.metrics(ctx.service, ctx.instance)
        )

    def due(self) -> bool:
        return self._now() >= self._next

    def publish(self, figures: Figures) -> None:
        """One Metrics message of ``figures``: each in the section and under the name its
        family gives it (``hddpg/metrics.py``)."""
        self._next = self._now() + self.period_s
        msg = Metrics(
            service=self.ctx.service,
            instance=self.ctx.instance,
            run=self.ctx.run_id,
            time_s=time.time(),
            counters={k: _counter(v) for k, v in figures.counters().items()},
            gauges={k: _gauge(v) for k, v in figures.gauges().items()},
        )
        self.publisher.put(encode(msg))


def _counter(v: float) -> int | float:
    """A count as an int (``12``, not ``12.0``); a total of seconds stays a float."""
    if isinstance(v, bool | int | np.integer):
        return int(v)
    return float(v)


def _gauge(v: float | None) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


class RateMeter:
    """Events per second over the last interval between two ``rate`` calls."""

    def __init__(self, now: Callable[[], float] = time.monotonic, *, start: float = 0.0) -> None:
        """``start``: the total so far (a resumed learner's update count), so the first
        rate counts only what happened since, not everything before."""
        self._now = now
        self._t = now()
        self._n = float(start)

    def rate(self, total: float) -> float:
        t = self._now()
        dt = t - self._t
        r = (total - self._n) / dt if dt > 0 else 0.0
        self._t, self._n = t, total
        return r


class Members:
    """Live liveliness tokens under a key expression (``history``: current ones at once).

    ``on_change(kind, name, alive)`` — ``kind`` "join" or "leave", ``name`` the token's
    last chunk, ``alive`` the count after it — runs on Zenoh's thread: keep it short.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key_expr: str,
        on_change: Callable[[str, str, int], None] | None = None,
    ) -> None:
        self._lock = threading.Lock()
        self.alive: set[str] = set()
        self.joined = 0
        self.left = 0
        self._on_change = on_change
        self._sub = session.liveliness().declare_subscriber(key_expr, self._on, history=True)

    def _on(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                if key in self.alive:
                    return
                self.alive.add(key)
                self.joined += 1
                kind = "join"
            elif key in self.alive:
                self.alive.discard(key)
                self.left += 1
                kind = "leave"
            else:
                return
            alive = len(self.alive)
        if self._on_change is not None:
            self._on_change(kind, key.rsplit("/", 1)[-1], alive)

    def count(self) -> int:
        with self._lock:
            return len(self.alive)

    def names(self) -> list[str]:
        with self._lock:
            return sorted(k.rsplit("/", 1)[-1] for k in self.alive)

    def undeclare(self) -> None:
        self._sub.undeclare()
