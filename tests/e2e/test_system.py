"""The whole system, as a user runs it: ``hddpg up`` with the smoke config starts a
router, the learner, 2 simulators and the evaluator as real processes on loopback; a
plain Zenoh client (raw zenoh API and json, none of our code) watches; stopping leaves a
run folder that a second ``hddpg up --run`` resumes from."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections import defaultdict
from pathlib import Path

import pytest
import torch
import zenoh

from protocol.session import free_tcp_port

pytestmark = pytest.mark.timeout(240)


class RawWatcher:
    """A plain Zenoh client: subscribes with the zenoh API and parses payloads as JSON."""

    def __init__(self, endpoint: str, run: str) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        deadline = time.monotonic() + 60
        while True:
            try:
                self.session = zenoh.open(conf)
                break
            except zenoh.ZError:
                assert time.monotonic() < deadline, "no router at " + endpoint
                time.sleep(0.05)
        self.lock = threading.Lock()
        self.metrics: dict[tuple[str, str], dict] = {}
        self.status: list[dict] = []
        self.evals: list[dict] = []
        self.experience: dict[str, int] = defaultdict(int)
        prefix = f"hddpg/v1/{run}"
        self.subs = [
            self.session.declare_subscriber(f"{prefix}/metrics/**", self._metrics),
            self.session.declare_subscriber(f"{prefix}/learner/status", self._status),
            self.session.declare_subscriber(f"{prefix}/eval/*", self._eval),
            self.session.declare_subscriber(f"{prefix}/experience/*", self._experience),
        ]

    def _json(self, sample) -> dict:
        return json.loads(sample.payload.to_bytes())

    def _metrics(self, sample) -> None:
        m = self._json(sample)
        with self.lock:
            self.metrics[(m["service"], m["instance"])] = m

    def _status(self, sample) -> None:
        with self.lock:
            self.status.append(self._json(sample))

    def _eval(self, sample) -> None:
        with self.lock:
            self.evals.append(self._json(sample))

    def _experience(self, sample) -> None:
        with self.lock:
            self.experience[str(sample.key_expr).rsplit("/", 1)[-1]] += 1

    def learner(self) -> dict:
        with self.lock:
            return self.metrics.get(("learner", "0"), {"counters": {}, "gauges": {}})

    def sim(self, i: int) -> dict:
        with self.lock:
            return self.metrics.get(("sim", str(i)), {"counters": {}, "gauges": {}})

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.session.close()


def wait_for(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while not (value := predicate()):
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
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
            state = (entry / "stat").read_text().split(") ", 1)[1][0]
        except OSError:
            continue
        if run.encode() in cmdline and state != "Z":
            found.append(int(entry.name))
    return found


def start_up(args: list[str], log: Path) -> subprocess.Popen:
    with log.open("ab") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "services.up", *args, "--no-view", "--grace-s", "10"],
            stdout=out, stderr=subprocess.STDOUT,
        )  # fmt: skip


def test_the_system_learns_evaluates_stops_and_resumes(tmp_path):
    run = f"e2e-{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    runs = tmp_path / "runs"
    common = ["--run", run, "--runs-dir", str(runs), "--listen", endpoint]
    up = start_up(["configs/smoke.toml", *common, "--episodes", "1000000"], tmp_path / "up1.log")
    watcher = RawWatcher(endpoint, run)
    try:
        # transitions flow from both simulators and the learner learns at U = 1 (± 10 %)
        wait_for(lambda: len(watcher.experience) == 2, 90, "experience from 2 simulators")
        wait_for(
            lambda: watcher.learner()["counters"].get("transitions_inserted", 0) >= 64 + 500,
            90,
            "500 transitions past the replay minimum",
        )
        u = watcher.learner()["gauges"]["achieved_u"]
        assert 0.9 <= u <= 1.1, u
        assert watcher.learner()["counters"]["lost_messages"] == 0
        # rising versions, and the simulators act on them
        versions = [s["weights_version"] for s in watcher.status]
        assert versions == sorted(versions) and len(set(versions)) >= 3
        for i in (0, 1):
            wait_for(lambda i=i: watcher.sim(i)["gauges"].get("weights_version", 0) > 1, 30,
                     f"sim {i} on a newer version")  # fmt: skip
        # the evaluator's test of exactly 10 episodes
        result = wait_for(lambda: watcher.evals and watcher.evals[0], 90, "an evaluation")
        assert result["episodes"] == 10 and result["schema"] == "hddpg.v1.EvalResult"
        assert watcher.learner()["schema"] == "hddpg.v1.Metrics"
    finally:
        up.send_signal(signal.SIGTERM)
        rc = up.wait(timeout=90)
        watcher.close()
    assert rc == 0, (tmp_path / "up1.log").read_text()[-3000:]
    assert processes_of(run) == []

    folder = runs / run
    logs = sorted(p.name for p in (folder / "logs").iterdir())
    assert logs == ["evaluator-0.log", "learner-0.log", "sim-0.log", "sim-1.log"]
    assert (folder / "config.toml").read_text() == Path("configs/smoke.toml").read_text()
    evals = [json.loads(line) for line in (folder / "eval.jsonl").read_text().splitlines()]
    assert evals and all(e["episodes"] == 10 for e in evals)
    assert (folder / "plots" / "learning_curves.png").stat().st_size > 0
    ckpts = sorted((folder / "checkpoints").glob("ckpt-*.pt"))
    state = torch.load(ckpts[-1], weights_only=True)
    assert state["clean"]
    updates, version = state["learner"]["update_count"], state["weights_version"]
    assert updates > 0 and version > 1

    # resume: the same version and update count as the checkpoint, then on to the target
    target = state["episodes"] + 30
    up = start_up([*common, "--episodes", str(target)], tmp_path / "up2.log")
    watcher = RawWatcher(endpoint, run)
    try:
        first = wait_for(lambda: watcher.status and watcher.status[0], 90, "the resumed status")
        assert (first["update_count"], first["weights_version"]) == (updates, version)
        assert first["episodes"] == state["episodes"]
        rc = up.wait(timeout=120)  # stops by itself at the target
    finally:
        if up.poll() is None:
            up.send_signal(signal.SIGTERM)
            up.wait(timeout=60)
        watcher.close()
    out = (tmp_path / "up2.log").read_text()
    assert rc == 0 and "episodes done" in out, out[-3000:]
    assert processes_of(run) == []
    final = torch.load(sorted((folder / "checkpoints").glob("ckpt-*.pt"))[-1], weights_only=True)
    assert final["episodes"] >= target and final["learner"]["update_count"] > updates
