"""System throughput: the distributed learner against the same learner fed from memory.

For each config (the default h-DDPG with the camera, and the image-free smoke config):

1. **in memory** (the baseline): a ``LearnerCore`` of the experiment, its replay filled
   with real experience — a simulator's ``ActingLoop`` (services/sim/loop.py: the real
   env, the untrained policy exploring) with in-memory seams, acted once per config —
   doing sample + update in a loop in this process, with the learner service's torch
   thread count — measured before and after the distributed runs and averaged, so a
   drift in machine load hits both sides;
2. **distributed**: a Zenoh router process, the learner service and 1, then 2,
   simulator services as separate processes (``python -m services.X``) on loopback, as
   ``hddpg up`` runs them (no evaluator); measured over a window from the learner's and
   simulators' own metrics: env steps/s, updates/s, achieved U, policy lag.

Ratios: distributed updates/s over in-memory updates/s (target ≥ 0.9), and the same for
updates per CPU second of the learner process (``/proc/<pid>/stat``), which separates
what Zenoh, decoding and replay insertion cost from CPU taken by simulators sharing
the cores. At U = 1 a learner is only as fast as the simulators feed it: when they are
the slower side, updates/s follow env steps/s and the wall-clock ratio says so.

    .venv/bin/python bench/system_throughput.py            # ~4 minutes
    .venv/bin/python bench/system_throughput.py --quick    # < 1 minute (smoke config only)

Writes bench/results/system_throughput.json.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from results_file import write_result

from agents.common.device import configure_cpu
from hddpg.machine import describe_machine
from protocol.keys import Keys
from protocol.messages import ExperienceBatch
from protocol.recorder import ExperienceRecorder
from protocol.router import router_process
from protocol.session import SessionConfig, open_session
from protocol.tap import LatestMetrics
from services.config import Experiment, load_experiment
from services.learner.core import LearnerCore
from services.learner.service import default_torch_threads
from services.sim.loop import (
    ActingLoop,
    MemorySink,
    MemoryWeights,
    ScheduledControl,
    first_episode_seeded,
)
from services.sim.registry import make_env

CLK_TCK = os.sysconf("SC_CLK_TCK")


def machine() -> str:
    return describe_machine(("torch", "pybullet", "eclipse-zenoh", "numpy"))


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(") ", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime + stime


# ---------------------------------------------------------------- in memory


def acted_experience(exp: Experiment, transitions: int) -> list[ExperienceBatch]:
    """``transitions`` steps of one simulator's ``ActingLoop`` into memory: the real env
    and the experiment's untrained policy exploring with its own defaults."""
    spec = exp.spec
    env = make_env(exp.env.scenario, exp.env.config)
    policy = exp.agent.make_policy(spec.obs_spec, device="cpu")
    policy.seed(0)
    batches: list[ExperienceBatch] = []
    acting = ActingLoop(
        env,
        policy,
        ExperienceRecorder("mem", frame_stack=spec.wire_frame_stack),
        weights=MemoryWeights(),
        sink=MemorySink(batches.append),
        control=ScheduledControl(),
        reset_seed=first_episode_seeded(0),
        batch_size=exp.sim.batch_size,
    )
    try:
        acting.run(lambda: acting.steps >= transitions)
        acting.send()
    finally:
        env.close()
    return batches


def in_memory(
    exp: Experiment, experience: list[ExperienceBatch], seconds: float
) -> dict[str, float]:
    """Updates/s of the experiment's learner sampling a replay of ``experience`` in this process."""
    threads = exp.learner.torch_threads or default_torch_threads()
    configure_cpu(threads)  # as the learner service does
    core = LearnerCore(exp, device=exp.learner.device)
    for batch in experience:
        core.ingest(batch)
    for _ in range(3):
        core.update()
    n, t0, c0 = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < seconds:
        core.update()
        n += 1
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"updates_per_s": n / wall, "updates_per_cpu_s": n / cpu, "torch_threads": threads}


# ---------------------------------------------------------------- distributed


def wait(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while not (value := predicate()):
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out waiting for {what}")
        time.sleep(0.1)
    return value


def distributed(
    config: str, sims: tuple[int, ...], warmup_s: float, window_s: float
) -> list[dict[str, float]]:
    run = f"bench-{uuid.uuid4().hex[:8]}"
    out = []
    with tempfile.TemporaryDirectory() as runs, router_process() as endpoint:

        def start(service: str, instance: str) -> subprocess.Popen:
            cmd = [sys.executable, "-m", f"services.{service}", "--config", config,
                   "--run", run, "--runs-dir", runs, "--instance", instance,
                   "--zenoh-mode", "client", "--zenoh-connect", endpoint,
                   "--log-level", "WARNING"]  # fmt: skip
            return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

        session = open_session(
            SessionConfig(mode="client", connect=(endpoint,), multicast_scouting=False)
        )
        tap = LatestMetrics(session, Keys(run).all_metrics)
        procs = [start("learner", "0")]
        learner_pid = procs[0].pid
        try:
            for n in sims:
                while len(procs) - 1 < n:
                    procs.append(start("sim", str(len(procs) - 1)))
                wait(lambda n=n: all(tap.get(f"sim/{i}") for i in range(n)), 120, "simulators")
                wait(lambda: (tap.get("learner/0") or {}).get("counters", {}).get("updates", 0) > 0,
                     180, "first updates")  # fmt: skip
                time.sleep(warmup_s)
                a = snapshot(tap, n, learner_pid)
                time.sleep(window_s)
                b = snapshot(tap, n, learner_pid)
                out.append(window(a, b, n))
        finally:
            for p in procs:
                p.send_signal(signal.SIGTERM)
            for p in procs:
                try:
                    p.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    p.kill()
            tap.close()
            session.close()
    return out


def snapshot(tap: LatestMetrics, sims: int, learner_pid: int) -> dict:
    return {
        "learner": tap.get("learner/0"),
        "sims": [tap.get(f"sim/{i}") for i in range(sims)],
        "cpu_s": cpu_seconds(learner_pid),
        "wall": time.monotonic(),
    }


def window(a: dict, b: dict, sims: int) -> dict[str, float]:
    la, lb = a["learner"], b["learner"]
    dt = lb["time_s"] - la["time_s"]
    updates = lb["counters"]["updates"] - la["counters"]["updates"]
    steps = sum(
        sb["counters"]["env_steps"] - sa["counters"]["env_steps"]
        for sa, sb in zip(a["sims"], b["sims"], strict=True)
    )
    sdt = np.mean(
        [sb["time_s"] - sa["time_s"] for sa, sb in zip(a["sims"], b["sims"], strict=True)]
    )
    cpu = b["cpu_s"] - a["cpu_s"]
    waited = lb["counters"]["waited_for_experience_s"] - la["counters"]["waited_for_experience_s"]
    credit_wait = np.mean(
        [
            (sb["counters"]["credit_wait_s"] - sa["counters"]["credit_wait_s"])
            / (sb["time_s"] - sa["time_s"])
            for sa, sb in zip(a["sims"], b["sims"], strict=True)
        ]
    )
    inserted = lb["counters"]["transitions_inserted"] - la["counters"]["transitions_inserted"]
    return {
        "sims": sims,
        "env_steps_per_s": steps / sdt,
        "updates_per_s": updates / dt,
        "updates_per_cpu_s": updates / cpu if cpu > 0 else float("nan"),
        "achieved_u": lb["gauges"]["achieved_u"],
        "window_u": updates / inserted if inserted else float("nan"),
        "policy_lag_versions": lb["gauges"].get("policy_lag_versions_mean"),
        "policy_lag_updates": lb["gauges"].get("policy_lag_updates_mean"),
        "lost_messages": lb["counters"]["lost_messages"],
        "learner_cpu_share": cpu / dt,
        "learner_waiting_fraction": waited / dt,
        "sim_credit_wait_fraction": float(credit_wait),
    }


# ---------------------------------------------------------------- main


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke config only, short windows")
    args = parser.parse_args()
    configs = {"image_free": "configs/smoke.toml"}
    if not args.quick:
        configs = {"camera": "configs/default.toml", **configs}
    warmup_s, window_s, mem_s = (3.0, 8.0, 4.0) if args.quick else (10.0, 30.0, 15.0)
    figures: dict[str, float] = {}
    ratios: dict[str, float] = {}
    rows = []
    for name, path in configs.items():
        exp = load_experiment(path)
        experience = acted_experience(exp, max(exp.min_replay, 2000))
        before = in_memory(exp, experience, mem_s / 2)
        windows = distributed(path, (1, 2), warmup_s, window_s)
        after = in_memory(exp, experience, mem_s / 2)  # the machine's drift averages out
        mem = {k: (before[k] + after[k]) / 2 for k in ("updates_per_s", "updates_per_cpu_s")}
        for key in ("updates_per_s", "updates_per_cpu_s"):
            figures[f"{name}.in_memory.{key}"] = mem[key]
            figures[f"{name}.in_memory.{key}.before"] = before[key]
            figures[f"{name}.in_memory.{key}.after"] = after[key]
        for w in windows:
            tag = f"{name}.sims_{w['sims']}"
            for key, value in w.items():
                if key != "sims":
                    figures[f"{tag}.{key}"] = value
            ratios[f"{tag}.updates_per_s_over_in_memory"] = (
                w["updates_per_s"] / mem["updates_per_s"]
            )
            ratios[f"{tag}.updates_per_cpu_s_over_in_memory"] = (
                w["updates_per_cpu_s"] / mem["updates_per_cpu_s"]
            )
            rows.append((name, w, mem))
    print_table(rows)
    write_result("system_throughput", figures, ratios, machine())


def print_table(rows) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title="system throughput: distributed learner vs the same learner in memory")
    t.caption = (
        "learner CPU: its process's CPU seconds per second; learner waits: time it "
        "waited for experience; sims wait: time simulators waited for credit"
    )
    for col in ("config", "sims", "env steps/s", "updates/s", "in-memory upd/s", "ratio",
                "upd per CPU s", "in-memory", "ratio", "U", "lag (versions)",
                "learner CPU", "learner waits", "sims wait"):  # fmt: skip
        t.add_column(col, justify="right")
    for name, w, mem in rows:
        t.add_row(
            name, str(w["sims"]), f"{w['env_steps_per_s']:.1f}", f"{w['updates_per_s']:.1f}",
            f"{mem['updates_per_s']:.1f}", f"{w['updates_per_s'] / mem['updates_per_s']:.2f}",
            f"{w['updates_per_cpu_s']:.1f}", f"{mem['updates_per_cpu_s']:.1f}",
            f"{w['updates_per_cpu_s'] / mem['updates_per_cpu_s']:.2f}", f"{w['achieved_u']:.3f}",
            f"{w['policy_lag_versions']:.2f}" if w["policy_lag_versions"] is not None else "-",
            f"{w['learner_cpu_share']:.0%}", f"{w['learner_waiting_fraction']:.0%}",
            f"{w['sim_credit_wait_fraction']:.0%}",
        )  # fmt: skip
    Console(width=160).print(t)


if __name__ == "__main__":
    main()
