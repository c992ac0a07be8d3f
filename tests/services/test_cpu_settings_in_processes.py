"""Every service process flushes subnormal floats to zero (``configure_cpu``; why:
bench/denormals.py): the learner, a simulator and the evaluator, each started as a real
process on the test router, log the flush they measure at their start. A service that
skipped ``configure_cpu`` logs "NOT flushed" and fails here — the function alone is
tested in tests/agents/test_device.py."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
import uuid

import pytest

SMOKE = "configs/smoke.toml"
START_S = 90.0


def test_learner_simulator_and_evaluator_processes_flush_subnormals(tmp_path, zenoh_router):
    run = f"cpu-{uuid.uuid4().hex[:8]}"
    logs, procs = {}, {}
    try:
        for service in ("learner", "sim", "evaluator"):
            logs[service] = tmp_path / f"{service}.log"
            with logs[service].open("wb") as out:
                procs[service] = subprocess.Popen(
                    [sys.executable, "-m", f"services.{service}", "--config", SMOKE,
                     "--run", run, "--runs-dir", str(tmp_path / "runs"),
                     "--zenoh-mode", "client", "--zenoh-connect", zenoh_router],
                    stdout=out, stderr=subprocess.STDOUT,
                )  # fmt: skip
        lines: dict[str, str] = {}
        deadline = time.monotonic() + START_S
        while len(lines) < len(procs):
            for service, log in logs.items():
                found = [
                    x for x in log.read_text(errors="replace").splitlines() if "subnormals" in x
                ]
                if found:
                    lines[service] = found[0]
                elif procs[service].poll() is not None:
                    pytest.fail(f"{service} exited: {log.read_text()[-2000:]}")
            if time.monotonic() > deadline:
                pytest.fail(f"no cpu line from {sorted(set(procs) - set(lines))} in {START_S} s")
            time.sleep(0.1)
    finally:
        for proc in procs.values():
            proc.send_signal(signal.SIGTERM)
        for proc in procs.values():
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    # the smoke config gives every service one torch thread
    expected = "torch threads 1, subnormals flushed to zero"
    wrong = {s: x for s, x in lines.items() if expected not in x}
    assert not wrong, wrong
