"""One lab run: the network (``links``), the real services in it, a bounded window with
its faults, what the tap saw, and the teardown — also on failure or Ctrl-C.

Every service is started as ``hddpg up`` starts it — ``python -m services.<name>
--config ... --run ... --zenoh-mode client --zenoh-connect <router>`` — but through
``ip netns exec <its namespace>``, connecting to the router's address on its own link.
Each is its own process group, stopped with SIGTERM (simulators first, so their last
batches reach the learner; the learner last), then SIGKILL after a grace period; the
namespaces' deletion kills anything left. ``loopback=True`` runs the same processes on
127.0.0.1 without namespaces: the baseline the lab's figures are quoted against.

Zenoh's shared memory is off in every lab process (``transport/shared_memory``): the
namespaces share the host's /dev/shm, so with it on the large payloads (weights, frame
batches) would bypass the shaped links.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from deploy.netlab.faults import Fault
from deploy.netlab.links import ROUTER_PORT, Network, Shape, check_can_build
from hddpg.errors import ConfigError
from services.config import load_experiment

GRACE_S = 20.0


@dataclass(frozen=True)
class Plan:
    """What one lab run does."""

    config: Path
    out: Path
    sims: int = 2
    sim_shape: Shape = field(default_factory=Shape)
    core_shape: Shape = field(default_factory=Shape)
    """The learner's and the evaluator's links (unshaped unless set)."""
    warmup_s: float = 10.0
    window_s: float = 60.0
    faults: tuple[Fault, ...] = ()
    partition_mode: str = "down"
    overrides: tuple[str, ...] = ()
    loopback: bool = False
    shared_memory: bool = False
    """Loopback only: leave Zenoh's shared memory on (what ``hddpg up`` does)."""
    evaluator: bool = True
    start_timeout_s: float = 180.0
    run_id: str = field(default_factory=lambda: f"netlab-{secrets.token_hex(3)}")

    def __post_init__(self) -> None:
        if not 1 <= self.sims <= 64:
            raise ConfigError(f"--sims {self.sims}: expected 1 to 64")
        if self.window_s <= 0 or self.warmup_s < 0:
            raise ConfigError("--window must be > 0 and --warmup ≥ 0 seconds")
        for f in self.faults:
            if f.end_s > self.window_s:
                raise ConfigError(f"fault {f.spec} ends after the {self.window_s:g} s window")
        if self.loopback and self.faults:
            raise ConfigError("faults need the namespaces: leave --loopback out")
        if self.partition_mode not in ("down", "blackhole"):
            raise ConfigError(f"--partition-mode {self.partition_mode!r}: down or blackhole")

    @property
    def sim_roles(self) -> list[str]:
        return [f"sim{i}" for i in range(self.sims)]

    @property
    def roles(self) -> list[str]:
        return ["learner", *(["evaluator"] if self.evaluator else []), *self.sim_roles]


class Child:
    """One process of the lab, in its own process group, output in its log."""

    def __init__(self, name: str, command: list[str], log: Path) -> None:
        self.name, self.command, self.log = name, command, log
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
        with log.open("ab") as out:
            self.proc = subprocess.Popen(
                command,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                env=env,
            )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def signal(self, sig: int) -> None:
        if self.alive():
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.pid, sig)

    def stop(self, grace_s: float = GRACE_S) -> int | None:
        """SIGTERM, then SIGKILL after ``grace_s``; the exit code (None if killed)."""
        self.signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            self.signal(signal.SIGKILL)
            self.proc.wait()
            return None

    def rss_kib(self) -> int | None:
        try:
            for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
        except OSError:
            pass
        return None


class Recording:
    """What the tap wrote, read as it grows: (arrival time, kind, key, data) rows."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows: list[dict[str, Any]] = []
        self._offset = 0

    def refresh(self) -> list[dict[str, Any]]:
        if not self.path.exists():
            return self.rows
        with self.path.open() as f:
            f.seek(self._offset)
            chunk = f.read()
        complete, _, _ = chunk.rpartition("\n")
        if complete:
            self._offset += len(complete.encode()) + 1
            self.rows += [json.loads(line) for line in complete.splitlines() if line]
        return self.rows

    def metrics(self, service: str, instance: str) -> list[dict[str, Any]]:
        return [
            r
            for r in self.refresh()
            if r["kind"] == "metrics" and r["key"].endswith(f"/metrics/{service}/{instance}")
        ]

    def latest(self, service: str, instance: str) -> dict[str, Any] | None:
        rows = self.metrics(service, instance)
        return rows[-1] if rows else None


def wait_for(predicate: Any, timeout_s: float, what: str, children: list[Child]) -> Any:
    """Poll until truthy; a dead child or the timeout raises ``LabRunError``."""
    deadline = time.monotonic() + timeout_s
    while not (value := predicate()):
        dead = [c.name for c in children if not c.alive()]
        if dead:
            raise LabRunError(f"{', '.join(dead)} exited while waiting for {what}")
        if time.monotonic() > deadline:
            raise LabRunError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(0.1)
    return value


class LabRunError(RuntimeError):
    """The lab's services did not come up or did not behave (the line says how)."""


class Lab:
    """Runs one ``Plan``; ``run()`` returns the raw observations for ``report``."""

    def __init__(self, plan: Plan) -> None:
        self.plan = plan
        self.out = plan.out
        self.lab_id = secrets.token_hex(2)
        self.net: Network | None = None
        self.children: dict[str, Child] = {}
        self.events: list[dict[str, Any]] = []
        """What the lab did, when (monotonic s): window start/end, each cut and heal."""
        self.samples: list[dict[str, Any]] = []
        """Link counters and memory, sampled every second of the window."""

    # -- set-up ------------------------------------------------------------------------
    def _write_files(self) -> tuple[Path, Path]:
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "logs").mkdir(exist_ok=True)
        exp = load_experiment(self.plan.config, overrides=list(self.plan.overrides))
        config = self.out / "config.toml"
        config.write_text(exp.source)
        zenoh_cfg = self.out / "zenoh.json5"
        shm = "true" if (self.plan.loopback and self.plan.shared_memory) else "false"
        zenoh_cfg.write_text(
            "// the lab's processes: no shared memory (it would bypass the links)\n"
            f"{{ scouting: {{ multicast: {{ enabled: false }} }},\n"
            f"  transport: {{ shared_memory: {{ enabled: {shm} }} }} }}\n"
        )
        return config, zenoh_cfg

    def _spawn(self, name: str, ns: str | None, args: list[str]) -> Child:
        prefix = [] if ns is None else ["ip", "netns", "exec", ns]
        child = Child(name, [*prefix, sys.executable, *args], self.out / "logs" / f"{name}.log")
        self.children[name] = child
        return child

    def _router_endpoint(self, role: str) -> str:
        if self.plan.loopback or self.net is None:
            return self._loopback_endpoint
        return f"tcp/{self.net.links[role].router_ip}:{ROUTER_PORT}"

    def start(self) -> None:
        plan = self.plan
        config, zenoh_cfg = self._write_files()
        if plan.loopback:
            from protocol.session import free_tcp_port

            self._loopback_endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
            listen, tap_connect, router_ns = self._loopback_endpoint, self._loopback_endpoint, None
        else:
            check_can_build()
            self.net = Network(self.lab_id, plan.roles)
            self.net.build()
            for role in plan.roles:
                self.net.shape(role, plan.sim_shape if role.startswith("sim") else plan.core_shape)
            listen = f"tcp/0.0.0.0:{ROUTER_PORT}"
            tap_connect, router_ns = f"tcp/127.0.0.1:{ROUTER_PORT}", self.net.router_ns
        router = self._spawn(
            "router",
            router_ns,
            ["-m", "protocol.router", "--zenoh-listen", listen, "--zenoh-config", str(zenoh_cfg)],
        )
        wait_for(lambda: "router listening" in router.text(), 60, "the router", [router])
        self.tap = Recording(self.out / "tap.jsonl")
        self._spawn(
            "tap",
            router_ns,
            [
                "-m",
                "deploy.netlab.observe",
                "--connect",
                tap_connect,
                "--run",
                plan.run_id,
                "--out",
                str(self.tap.path),
            ],
        )
        for role in plan.roles:
            service, instance = ("sim", role[3:]) if role.startswith("sim") else (role, "0")
            ns = None if self.net is None else self.net.links[role].ns
            self._spawn(
                role,
                ns,
                [
                    "-m",
                    f"services.{service}",
                    "--config",
                    str(config),
                    "--run",
                    plan.run_id,
                    "--runs-dir",
                    str(self.out / "runs"),
                    "--instance",
                    instance,
                    "--zenoh-mode",
                    "client",
                    "--zenoh-connect",
                    self._router_endpoint(role),
                    "--zenoh-config",
                    str(zenoh_cfg),
                    "--log-level",
                    "INFO",
                ],
            )

    def wait_ready(self) -> float:
        """Until the learner updates and every simulator acts on published weights."""
        t = time.monotonic()

        def ready() -> bool:
            learner = self.tap.latest("learner", "0")
            if not learner or learner["data"]["counters"].get("updates", 0) <= 0:
                return False
            for i in range(self.plan.sims):
                sim = self.tap.latest("sim", str(i))
                if not sim or (sim["data"]["gauges"].get("weights_version") or 0) < 1:
                    return False
            return True

        wait_for(
            ready,
            self.plan.start_timeout_s,
            "the learner to update and every simulator to act on its weights",
            list(self.children.values()),
        )
        return time.monotonic() - t

    # -- the window --------------------------------------------------------------------
    def _event(self, what: str, **more: Any) -> None:
        self.events.append({"t": time.monotonic(), "what": what, **more})

    def _sample(self) -> None:
        row: dict[str, Any] = {"t": time.monotonic(), "rss_kib": {}, "links": {}}
        for name, child in self.children.items():
            row["rss_kib"][name] = child.rss_kib()
        if self.net is not None:
            for role in self.plan.roles:
                with contextlib.suppress(Exception):
                    row["links"][role] = self.net.counters(role)
        self.samples.append(row)

    def _apply(self, fault: Fault, action: str) -> None:
        assert self.net is not None
        targets = list(self.net.links) if fault.kind == "router-cut" else [str(fault.target)]
        for role in targets:
            if action == "cut":
                if fault.kind == "router-cut":
                    self.net.cut_router_end(role)
                else:
                    self.net.cut(role, self.plan.partition_mode)
            else:
                self.net.heal(role)
        self._event(action, fault=fault.spec, targets=targets)

    def window(self) -> None:
        """Warm up, then the measured window with its faults, sampling every second."""
        time.sleep(self.plan.warmup_s)
        steps = sorted(
            (t, i, f, action) for i, f in enumerate(self.plan.faults) for t, action in f.steps()
        )
        t0 = time.monotonic()
        self._event("window_start")
        self._sample()
        next_sample = t0 + 1.0
        while (now := time.monotonic()) < t0 + self.plan.window_s:
            while steps and t0 + steps[0][0] <= now:
                _, _, fault, action = steps.pop(0)
                self._apply(fault, action)
            if now >= next_sample:
                self._sample()
                next_sample += 1.0
            dead = [n for n, c in self.children.items() if not c.alive()]
            if dead:
                raise LabRunError(f"{', '.join(dead)} exited during the window")
            wake = min([next_sample, t0 + self.plan.window_s] + [t0 + s[0] for s in steps[:1]])
            time.sleep(max(0.0, min(0.2, wake - time.monotonic())))
        for _, _, fault, action in steps:  # (none: faults end inside the window)
            self._apply(fault, action)
        self._sample()
        self._event("window_end")

    # -- teardown ----------------------------------------------------------------------
    def stop(self) -> dict[str, int | None]:
        """Simulators first (their last batches reach the learner), then the evaluator,
        then — once its metrics have counted every batch — the learner, the tap, the
        router. Exit codes by name."""
        codes: dict[str, int | None] = {}
        sims = [c for n, c in self.children.items() if n.startswith("sim")]
        threads = [
            threading.Thread(target=lambda c=c: codes.__setitem__(c.name, c.stop())) for c in sims
        ]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        self._event("sims_stopped")
        time.sleep(3.0)  # two learner metrics periods: its counters after the last batch
        self._event("final_metrics")
        for name in ("evaluator", "learner", "tap", "router"):
            if name in self.children:
                codes[name] = self.children[name].stop()
        return codes

    def close(self) -> None:
        for child in self.children.values():
            child.signal(signal.SIGKILL)
        for child in self.children.values():
            with contextlib.suppress(Exception):
                child.proc.wait(timeout=10)
        if self.net is not None:
            self.net.close()

    def run(self) -> dict[str, Any]:
        """Start, wait, measure, stop, tear down; the observations (``report.summarise``)."""
        codes: dict[str, int | None] = {}
        try:
            self.start()
            ready_s = self.wait_ready()
            self.window()
            codes = self.stop()
        finally:
            self.close()
        return {
            "plan": plan_record(self.plan),
            "ready_s": ready_s,
            "events": self.events,
            "samples": self.samples,
            "tap": self.tap.refresh(),
            "exit_codes": codes,
        }


def plan_record(plan: Plan) -> dict[str, Any]:
    return {
        "config": str(plan.config),
        "overrides": list(plan.overrides),
        "sims": plan.sims,
        "sim_link": plan.sim_shape.describe() if not plan.loopback else "loopback",
        "rate_bps": plan.sim_shape.rate_bps,
        "loss_pct": plan.sim_shape.loss_pct,
        "core_link": plan.core_shape.describe() if not plan.loopback else "loopback",
        "warmup_s": plan.warmup_s,
        "window_s": plan.window_s,
        "faults": [f.spec for f in plan.faults],
        "partition_mode": plan.partition_mode,
        "loopback": plan.loopback,
        "shared_memory": plan.loopback and plan.shared_memory,
        "run_id": plan.run_id,
    }
