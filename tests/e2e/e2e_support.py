"""Real processes for the end-to-end tests: a Zenoh router that can be killed and started
again on the same port, each service as ``python -m services.<name>``, a plain Zenoh
observer (raw zenoh API, JSON and msgpack, none of our code), and what /proc says about
a process. Everything waits on conditions with generous timeouts, never on bare sleeps:
CI machines are slow and shared."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zenoh

from protocol.session import free_tcp_port

SMOKE = "configs/smoke.toml"
START_S = 120.0
"""How long a process may take to start and connect on a slow, loaded machine."""
PATIENCE = float(os.environ.get("HDDPG_E2E_PATIENCE", "3"))
"""Every timeout here is stretched by this factor (``$HDDPG_E2E_PATIENCE``, default 3).
The stated figures are what a quiet 2-core machine needs with room to spare; a loaded CI
box, or tests at nice 19 beside training runs, needs more. Waits end on their condition,
so a passing run never waits longer for it; only a failure is reported later."""


def wait_for(predicate: Callable[[], Any], timeout_s: float, what: str) -> Any:
    """Poll ``predicate`` until truthy and return its value; fail naming ``what`` after
    ``timeout_s`` (× ``PATIENCE``)."""
    deadline = time.monotonic() + timeout_s * PATIENCE
    while not (value := predicate()):
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s * PATIENCE:g} s waiting for {what}")
        time.sleep(0.05)
    return value


def processes_of(run: str) -> list[int]:
    """Pids of live processes whose command line names the run (read from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if run.encode() in cmdline and pid_alive(int(entry.name)):
            found.append(int(entry.name))
    return found


def pid_alive(pid: int) -> bool:
    """Whether ``pid`` is a running process (not gone, not a zombie)."""
    try:
        os.kill(pid, 0)
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(") ", 1)[1][0]
    except (ProcessLookupError, FileNotFoundError, IndexError):
        return False
    except PermissionError:
        return True
    return state != "Z"


def rss_kib(pid: int) -> int:
    """Resident memory of ``pid`` in KiB (``VmRSS`` of /proc/<pid>/status)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError(f"no VmRSS for {pid}")


TCP_ESTABLISHED, TCP_CLOSE_WAIT = "01", "08"


def tcp_states_to(pid: int, port: int) -> list[str]:
    """States (hex, as /proc/net/tcp writes them) of the TCP sockets of ``pid`` whose
    remote port is ``port``: ``01`` established, ``08`` closed by the peer but not yet by
    ``pid`` (it has not noticed)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    states = []
    for table in ("tcp", "tcp6"):
        lines = Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]
        for line in lines:
            fields = line.split()
            remote, state, inode = fields[2], fields[3], fields[9]
            if inode in inodes and int(remote.rsplit(":", 1)[1], 16) == port:
                states.append(state)
    return states


def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_tcp_port()}"


class Process:
    """One child process, its output in ``log``, stopped (SIGKILL) at teardown at the latest."""

    def __init__(
        self, name: str, command: list[str], log: Path, env: dict[str, str] | None = None
    ) -> None:
        self.name, self.command, self.log = name, command, log
        self.env = None if env is None else {**os.environ, **env}
        self.proc: subprocess.Popen | None = None
        self.started_at = 0.0

    def start(self) -> Process:
        self.log.parent.mkdir(parents=True, exist_ok=True)
        with self.log.open("ab") as out:
            self.proc = subprocess.Popen(
                self.command,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                env=self.env,
            )
        self.started_at = time.monotonic()
        return self

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def kill(self) -> None:
        """SIGKILL (kill -9) and reap."""
        if self.alive():
            os.kill(self.pid, signal.SIGKILL)
        if self.proc is not None:
            self.proc.wait()

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 60.0) -> tuple[int, float]:
        """Send ``sig`` and wait for the exit: (exit code, seconds it took)."""
        assert self.proc is not None
        t = time.monotonic()
        self.proc.send_signal(sig)
        try:
            rc = self.proc.wait(timeout=timeout_s * PATIENCE)
        except subprocess.TimeoutExpired:
            self.kill()
            pytest.fail(f"{self.name} did not exit within {timeout_s} s of {sig!r}")
        return rc, time.monotonic() - t

    def text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""


class Router(Process):
    """``python -m protocol.router`` on one endpoint: kill -9 it, start it again there."""

    def __init__(self, endpoint: str, log: Path) -> None:
        cmd = [sys.executable, "-m", "protocol.router", "--zenoh-listen", endpoint]
        super().__init__("router", cmd, log)
        self.endpoint = endpoint
        self.starts = 0

    def start(self) -> Router:
        super().start()
        self.starts += 1
        wait_for(
            lambda: self.text().count("router listening") >= self.starts,
            START_S,
            "the router listening",
        )
        return self


class System:
    """The services of one run as separate processes, clients of ``endpoint``."""

    def __init__(
        self, tmp: Path, run: str, endpoint: str, config: str | Path = SMOKE, *, log_level="INFO"
    ) -> None:
        self.tmp, self.run, self.endpoint = tmp, run, endpoint
        self.config, self.log_level = str(config), log_level
        self.runs = tmp / "runs"
        self.processes: list[Process] = []

    @property
    def folder(self) -> Path:
        return self.runs / self.run

    def service(
        self,
        service: str,
        instance: str,
        *,
        log_level: str | None = None,
        env: dict[str, str] | None = None,
    ) -> Process:
        """Start ``python -m services.<service>`` (a new log file per start), with ``env``
        added to this process's environment."""
        n = sum(p.name.startswith(f"{service}-{instance}") for p in self.processes)
        cmd = [
            sys.executable, "-m", f"services.{service}", "--config", self.config,
            "--run", self.run, "--runs-dir", str(self.runs), "--instance", instance,
            "--zenoh-mode", "client", "--zenoh-connect", self.endpoint,
            "--log-level", log_level or self.log_level,
        ]  # fmt: skip
        name = f"{service}-{instance}" + (f".{n}" if n else "")
        proc = Process(name, cmd, self.tmp / "logs" / f"{name}.log", env).start()
        self.processes.append(proc)
        return proc

    def close(self) -> None:
        for p in self.processes:
            p.kill()


class Observer:
    """A plain Zenoh client of one run: metrics, status and evaluation results (JSON),
    the (sim, incarnation, seq) of every experience message (msgpack), and liveliness."""

    def __init__(
        self, endpoint: str, run: str, *, experience: bool = False, weights: bool = False
    ) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        # back within 0.1 s of a restarted router, so it times the services, not itself
        retry = {"period_init_ms": 50, "period_max_ms": 100, "period_increase_factor": 2}
        conf.insert_json5("connect/retry", json.dumps(retry))
        deadline = time.monotonic() + START_S
        while True:
            try:
                self.session = zenoh.open(conf)
                break
            except zenoh.ZError:
                assert time.monotonic() < deadline, "no router at " + endpoint
                time.sleep(0.05)
        self.lock = threading.Lock()
        self.metrics: dict[tuple[str, str], dict] = {}
        self.history: list[tuple[float, dict]] = []
        self.status: list[dict] = []
        self.evals: list[dict] = []
        self.experience: dict[str, int] = defaultdict(int)
        self.sequences: dict[tuple[str, int], list[int]] = defaultdict(list)
        self.alive: set[str] = set()
        self.liveliness: list[tuple[float, str, str]] = []
        self.prefix = prefix = f"hddpg/v1/{run}"
        self.subs = [
            self.session.declare_subscriber(f"{prefix}/metrics/**", self._metrics),
            self.session.declare_subscriber(f"{prefix}/learner/status", self._status),
            self.session.declare_subscriber(f"{prefix}/eval/*", self._eval),
            self.session.liveliness().declare_subscriber(
                f"{prefix}/alive/**", self._alive, history=True
            ),
        ]
        if experience:
            self.subs.append(
                self.session.declare_subscriber(f"{prefix}/experience/*", self._experience)
            )
        self.weights: list[tuple[int, int]] = []
        """(version, checksum) of every Weights message that unpacks, in arrival order."""
        if weights:
            self.subs.append(self.session.declare_subscriber(f"{prefix}/weights", self._weights))

    @staticmethod
    def _json(sample) -> dict:
        return json.loads(sample.payload.to_bytes())

    def _metrics(self, sample) -> None:
        m = self._json(sample)
        m["_at"] = time.monotonic()  # when it arrived (the observer's clock)
        with self.lock:
            self.metrics[(m["service"], m["instance"])] = m
            self.history.append((m["_at"], m))

    def _status(self, sample) -> None:
        with self.lock:
            self.status.append(self._json(sample))

    def _eval(self, sample) -> None:
        with self.lock:
            self.evals.append(self._json(sample))

    def _experience(self, sample) -> None:
        head = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
        with self.lock:
            self.experience[str(sample.key_expr).rsplit("/", 1)[-1]] += 1
            self.sequences[(head["sim"], head["incarnation"])].append(head["seq"])

    def _weights(self, sample) -> None:
        try:
            head = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
            pair = (int(head["version"]), int(head["checksum"]))
        except Exception:  # junk on the weights key: not weights
            return
        with self.lock:
            self.weights.append(pair)

    def _alive(self, sample) -> None:
        name = "/".join(str(sample.key_expr).split("/")[-2:])
        kind = "join" if sample.kind == zenoh.SampleKind.PUT else "leave"
        with self.lock:
            (self.alive.add if kind == "join" else self.alive.discard)(name)
            self.liveliness.append((time.monotonic(), name, kind))

    def of(self, service: str, instance: str = "0") -> dict:
        """The newest metrics of a service instance (empty counters/gauges before any)."""
        with self.lock:
            return self.metrics.get((service, instance), {"counters": {}, "gauges": {}})

    def counter(self, service: str, instance: str, name: str, default: float = 0.0) -> float:
        return self.of(service, instance)["counters"].get(name, default)

    def gauge(self, service: str, instance: str, name: str) -> Any:
        return self.of(service, instance)["gauges"].get(name)

    def learner(self) -> dict:
        return self.of("learner", "0")

    def sim(self, i: int | str) -> dict:
        return self.of("sim", str(i))

    def since(self, t: float, service: str, instance: str = "0") -> list[dict]:
        """Metrics of a service instance received after monotonic time ``t``."""
        with self.lock:
            return [
                m for at, m in self.history
                if at > t and (m["service"], m["instance"]) == (service, instance)
            ]  # fmt: skip

    def joined_after(self, t: float, name: str) -> float | None:
        """When the liveliness token ``name`` (``sim/a``) appeared after time ``t``."""
        with self.lock:
            return next((at for at, n, k in self.liveliness if at > t and n == name
                         and k == "join"), None)  # fmt: skip

    def back_after(self, t: float, name: str) -> float | None:
        """When the token ``name`` was seen again after time ``t`` (a router restart): its
        join event, or — when it rejoined before this session's subscriber was declared
        again on the new router, so no join reaches it — the router's answer that the
        token is there now."""
        if (at := self.joined_after(t, name)) is not None:
            return at
        key = f"{self.prefix}/alive/{name}"
        present = any(r.ok is not None for r in self.session.liveliness().get(key, timeout=2))
        return time.monotonic() if present else None

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.session.close()


def incarnation_of(sim_log: str) -> int:
    """The incarnation a simulator's log announces at start."""
    m = re.search(r"incarnation (\d+)", sim_log)
    assert m, "no incarnation in the simulator's log"
    return int(m.group(1))


def sent_sequences(sim_log: str) -> list[int]:
    """The sequence numbers a simulator logged as sent (``--log-level DEBUG``)."""
    return [int(s) for s in re.findall(r"sent seq (\d+):", sim_log)]


def smoke_variant(tmp: Path, name: str, *, replace=None, **update: dict[str, Any]) -> Path:
    """configs/smoke.toml with whole tables replaced (``replace``) or some of their keys
    changed (``update``), written to a config file in ``tmp``."""
    import tomllib

    data = tomllib.loads(Path(SMOKE).read_text())
    data.update(replace or {})
    for table, values in update.items():
        data.setdefault(table, {}).update(values)
    path = tmp / f"{name}.toml"
    path.write_text(_toml(data))
    return path


def _toml(data: dict[str, dict[str, Any]]) -> str:
    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list | tuple):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines = []
    for table, values in data.items():
        lines.append(f"[{table}]")
        lines += [f"{k} = {value(v)}" for k, v in values.items()]
        lines.append("")
    return "\n".join(lines)
