"""``hddpg up CONFIG``: one whole run on this machine — a Zenoh router, the learner, N
simulators and the evaluator as separate processes — with a live view.

``up`` opens a router-mode session listening on ``tcp/127.0.0.1:7447`` (``--listen``),
so outside clients (``hddpg watch``, a plain Zenoh script, more simulators started by
hand) can join, and starts each service as ``python -m services.<name> ... --zenoh-mode
client --zenoh-connect <endpoint>``, its output in ``runs/<run>/logs/<service>-<i>.log``
and in its own session (process group), so a Ctrl-C in the terminal reaches ``up``
only. The view is built only from what arrives on the metrics and evaluation keys.

It stops on Ctrl-C / SIGTERM, or when the learner's global episode count (its metrics)
reaches ``[run].episodes`` (``--episodes``): simulators and the evaluator get SIGTERM
first (then SIGKILL after ``--grace-s``), the learner last, so it takes the final
experience and writes its final checkpoint. ``--run ID`` resumes that run from its
folder (its saved config, its newest checkpoint).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.common import health_report as health
from hddpg.config import load_toml
from hddpg.errors import ConfigError
from protocol.keys import Keys, validate_name
from protocol.session import LOCAL_ROUTER, SessionConfig, open_session
from protocol.tap import Tap, TapItem
from services.config import Experiment, experiment_from_mapping, load_experiment
from services.runs import RunFolder

DEFAULT_LISTEN = LOCAL_ROUTER
SERVICES = ("learner", "sim", "evaluator")


@dataclass
class Child:
    service: str
    instance: str
    command: list[str]
    log: Path
    process: subprocess.Popen | None = None
    reported: bool = False

    @property
    def name(self) -> str:
        return f"{self.service}-{self.instance}"

    def start(self) -> None:
        self.log.parent.mkdir(parents=True, exist_ok=True)
        with self.log.open("ab") as out:
            self.process = subprocess.Popen(
                self.command,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,  # its own process group: Ctrl-C reaches `up` only
            )

    def poll(self) -> int | None:
        return None if self.process is None else self.process.poll()

    def signal(self, sig: int) -> None:
        if self.process is not None and self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, sig)


def connect_endpoint(listen: str) -> str:
    """Where children connect for a listen endpoint (a wildcard host means loopback)."""
    proto, _, addr = listen.partition("/")
    host, _, port = addr.rpartition(":")
    if host in ("0.0.0.0", ""):
        host = "127.0.0.1"
    elif host in ("[::]", "::"):
        host = "[::1]"
    return f"{proto}/{host}:{port}"


def new_run_id(exp: Experiment, root: Path) -> str:
    base = f"{exp.run.id}-{time.strftime('%Y%m%d-%H%M%S')}"[:60]
    run_id, n = base, 1
    while (root / run_id).exists():
        n += 1
        run_id = f"{base}-{n}"
    return run_id


def plan_children(
    exp: Experiment, folder: RunFolder, endpoint: str, sims: int, log_level: str
) -> list[Child]:
    def command(service: str, instance: str) -> list[str]:
        return [
            sys.executable, "-m", f"services.{service}",
            "--config", str(folder.config), "--run", folder.run_id,
            "--runs-dir", str(Path(folder.root).resolve()), "--instance", instance,
            "--zenoh-mode", "client", "--zenoh-connect", endpoint, "--log-level", log_level,
        ]  # fmt: skip

    plan = [("learner", "0")] + [("sim", str(i)) for i in range(sims)] + [("evaluator", "0")]
    return [Child(s, i, command(s, i), folder.log_file(s, i)) for s, i in plan]


# ---------------------------------------------------------------- the live view


@dataclass
class LiveState:
    """What the view shows: the newest Metrics per service instance and EvalResult per
    kind, as received (plain JSON)."""

    metrics: dict[tuple[str, str], dict[str, Any]] = field(default_factory=dict)
    evals: dict[str, dict[str, Any]] = field(default_factory=dict)
    alive: set[str] = field(default_factory=set)
    changes: list[str] = field(default_factory=list)
    """Liveliness changes and test results not yet printed, for the plain-line view."""
    received: int = 0
    tests: int = 0

    def take(self, item: TapItem) -> None:
        if item.liveliness:
            name = "/".join(item.key.split("/")[-2:])
            (self.alive.add if item.kind == "join" else self.alive.discard)(name)
            self.changes.append(f"{name} {'joined' if item.kind == 'join' else 'left'}")
            del self.changes[:-100]
            return
        try:
            obj = json.loads(item.payload)
        except (ValueError, UnicodeDecodeError):
            return
        if not isinstance(obj, dict):
            return
        self.received += 1
        if obj.get("schema") == "hddpg.v1.Metrics":
            self.metrics[(str(obj.get("service")), str(obj.get("instance")))] = obj
        elif obj.get("schema") == "hddpg.v1.EvalResult":
            self.evals[str(obj.get("kind"))] = obj
            self.tests += 1
            self.changes.append(test_line(obj))
            del self.changes[:-100]

    def learner(self) -> dict[str, Any]:
        for (service, _), m in self.metrics.items():
            if service == "learner":
                return m
        return {}

    def episodes(self) -> int | None:
        value = self.learner().get("counters", {}).get("episodes")
        return None if value is None else int(value)


def _fmt(v: Any, spec: str = ".3g") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "nan"
    return format(v, spec) if isinstance(v, int | float) else str(v)


def render(state: LiveState, header: str) -> Any:
    from rich.console import Group
    from rich.table import Table

    lm = state.learner()
    c, g = lm.get("counters", {}), lm.get("gauges", {})
    learner = Table(title="learner", expand=True)
    cols = ("updates", "upd/s", "replay", "U", "lag (versions)", "weights v", "episodes",
            "rejected", "lost msgs")  # fmt: skip
    for col in cols:
        learner.add_column(col, justify="right")
    if lm:
        learner.add_row(
            _fmt(c.get("updates"), ".0f"), _fmt(g.get("updates_per_s"), ".1f"),
            _fmt(g.get("replay_size"), ".0f"), _fmt(g.get("achieved_u"), ".3f"),
            _fmt(g.get("policy_lag_versions_mean"), ".2f"), _fmt(g.get("weights_version"), ".0f"),
            _fmt(c.get("episodes"), ".0f"), _fmt(c.get("rejected_experience"), ".0f"),
            _fmt(c.get("lost_messages"), ".0f"),
        )  # fmt: skip
    losses = "  ".join(
        f"{k.removeprefix('loss.')}={_fmt(v)}" for k, v in g.items() if k.startswith("loss.")
    )
    sims = Table(title="simulators", expand=True)
    for col in ("sim", "steps", "steps/s", "episodes", "return", "weights v", "credit wait s",
                "alive"):  # fmt: skip
        sims.add_column(col, justify="right")
    for (service, inst), m in sorted(state.metrics.items()):
        if service != "sim":
            continue
        sc, sg = m.get("counters", {}), m.get("gauges", {})
        sims.add_row(
            inst, _fmt(sc.get("env_steps"), ".0f"), _fmt(sg.get("env_steps_per_s"), ".1f"),
            _fmt(sc.get("episodes"), ".0f"), _fmt(sg.get("return_mean"), ".2f"),
            _fmt(sg.get("weights_version"), ".0f"), _fmt(sc.get("credit_wait_s"), ".1f"),
            "yes" if f"sim/{inst}" in state.alive else "gone",
        )  # fmt: skip
    lines = [test_line(state.evals[kind]) for kind in ("basic", "compound") if kind in state.evals]
    alive = "alive: " + (", ".join(sorted(state.alive)) or "-")
    return Group(
        header, learner, losses, *health.lines(g), sims, *(lines or ["no test yet"]), alive
    )


def test_line(e: dict[str, Any]) -> str:
    """One EvalResult as the view shows it."""
    if e.get("kind") == "compound":
        return (
            f"compound test @ episode {e.get('global_episode')}: success "
            f"{_fmt(e.get('success_rate'), '.0%')}, reward {_fmt(e.get('reward_mean'), '.2f')}"
            f" ± {_fmt(e.get('reward_std'), '.2f')}, steps {_fmt(e.get('steps_mean'), '.1f')}"
        )
    p = ", ".join(_fmt(x, ".2f") for x in e.get("actor_reward_per_action", []))
    return f"basic test @ episode {e.get('global_episode')}: reward per action [{p}]"


def summary_line(state: LiveState, elapsed_s: float) -> str:
    lm = state.learner()
    c, g = lm.get("counters", {}), lm.get("gauges", {})
    steps = sum(
        m.get("counters", {}).get("env_steps", 0)
        for (s, _), m in state.metrics.items()
        if s == "sim"
    )
    return (
        f"[{elapsed_s:6.1f} s] episodes {_fmt(c.get('episodes'), '.0f')} updates "
        f"{_fmt(c.get('updates'), '.0f')} ({_fmt(g.get('updates_per_s'), '.1f')}/s) env steps "
        f"{steps:.0f} U {_fmt(g.get('achieved_u'), '.3f')} weights v"
        f"{_fmt(g.get('weights_version'), '.0f')} tests {state.tests}"
    )


# ---------------------------------------------------------------- main


def resolve_run(args: argparse.Namespace) -> tuple[Experiment, RunFolder, bool]:
    """The experiment and run folder, and whether the run is resumed."""
    if args.config is None and args.run is None:
        raise ConfigError("up: give an experiment file (CONFIG) or --run ID to resume")
    if args.run is not None:
        validate_name(args.run, "--run")
    overrides = [*args.set, *([f"run.seed={args.seed}"] if args.seed is not None else [])]
    if overrides and args.config is None:
        raise ConfigError("up: --set and --seed need CONFIG (a resumed run keeps its own)")
    probe = (
        load_experiment(args.config, resolve_env=False, overrides=overrides)
        if args.config
        else None
    )
    root = Path(args.runs_dir or (probe.run.dir if probe else "runs"))
    if args.run is not None and RunFolder(root, args.run).exists():
        folder = RunFolder(root, args.run)
        saved = folder.config.read_text()
        if probe is not None and probe.source != saved:
            raise ConfigError(
                f"--run {args.run}: that run exists with another config "
                f"({folder.config}); leave CONFIG out to resume it"
            )
        exp = experiment_from_mapping(load_toml(folder.config), source=saved)
        return exp, folder, True
    if args.config is None:
        raise ConfigError(f"--run {args.run}: no run folder {root / args.run} to resume")
    exp = load_experiment(args.config, overrides=overrides)
    folder = RunFolder(root, args.run or new_run_id(exp, root))
    folder.create(exp.source)
    return exp, folder, False


class Up:
    """One ``hddpg up``: the router session, the children, the view, the stop rules."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.exp, self.folder, self.resumed = resolve_run(args)
        self.target = args.episodes if args.episodes is not None else self.exp.episodes
        self.sims = args.sims if args.sims is not None else self.exp.sim.count
        if self.sims < 0 or self.target < 1:
            raise ConfigError("up: --sims must be >= 0 and --episodes >= 1")
        self.keys = Keys(self.folder.run_id)
        self.stop = threading.Event()
        self.stopped_by: list[str] = []
        self.children: list[Child] = []
        self.state = LiveState()
        self.started = time.monotonic()

    def on_signal(self, signum: int, _frame: object) -> None:
        if self.stop.is_set():  # a second Ctrl-C: no more waiting
            for child in self.children:
                child.signal(signal.SIGKILL)
        self.stopped_by.append(signal.Signals(signum).name)
        self.stop.set()

    def run(self) -> int:
        args, exp, folder = self.args, self.exp, self.folder
        signal.signal(signal.SIGINT, self.on_signal)
        signal.signal(signal.SIGTERM, self.on_signal)
        session = open_session(SessionConfig(mode="router", listen=(args.listen,)))
        print(
            f"hddpg up: run {folder.run_id} ({'resumed' if self.resumed else 'new'}) on "
            f"{args.listen}; folder {folder.path}; {exp.agent.algorithm} on "
            f"{exp.env.scenario}, {self.sims} simulators, until {self.target} episodes",
            flush=True,
        )
        keys = self.keys
        taps = [Tap(session, keys.all_metrics, alive_expr=keys.all_alive)]
        taps.append(Tap(session, keys.all_eval))
        code = 0
        try:
            endpoint = connect_endpoint(args.listen)
            self.children = plan_children(exp, folder, endpoint, self.sims, args.log_level)
            info = folder.read_info()
            start = {"time": time.time(), "endpoint": args.listen, "episodes": self.target}
            start["commands"] = {c.name: c.command for c in self.children}
            info.setdefault("starts", []).append(start)
            info.update(run=folder.run_id, algorithm=exp.agent.algorithm, scenario=exp.env.scenario)
            folder.write_info(info)
            for child in self.children:
                child.start()
            code = self.watch(taps)
        finally:
            stop_children(self.children, args.grace_s)
            for tap in taps:
                tap.close()
            session.close()
        for child in self.children:
            rc = child.poll()
            if rc not in (0, None, -signal.SIGTERM):
                print(f"hddpg up: {child.name} exited with {rc} (see {child.log})", file=sys.stderr)
        why = self.stopped_by[0] if self.stopped_by else "done"
        print(
            f"hddpg up: stopped ({why}) after {time.monotonic() - self.started:.1f} s; run "
            f"folder {folder.path}; resume with: hddpg up --run {folder.run_id}",
            flush=True,
        )
        return code

    def watch(self, taps: list[Tap]) -> int:
        """Show the view until the run is done, stopped, or the learner is gone."""
        from rich.console import Console
        from rich.live import Live

        console = Console()
        state, header = self.state, f"run {self.folder.run_id}  ({self.folder.path})"
        live = None
        if console.is_terminal and not self.args.no_view:
            live = Live(render(state, header), console=console, refresh_per_second=2)
            live.start()
        next_line = 0.0
        try:
            while not self.stop.is_set():
                for tap in taps:
                    while (item := tap.get(0.0)) is not None:
                        state.take(item)
                episodes = state.episodes()
                if episodes is not None and episodes >= self.target:
                    self.stopped_by.append(f"{episodes} episodes done")
                    return 0
                for child in self.children:
                    rc = child.poll()
                    if rc is not None and not child.reported:
                        child.reported = True
                        console.print(f"{child.name} exited with {rc} (log: {child.log})")
                        if child.service == "learner":
                            self.stopped_by.append("the learner exited")
                            return 1
                elapsed = time.monotonic() - self.started
                if live is not None:
                    live.update(render(state, f"{header}  {elapsed:.0f} s, target {self.target}"))
                else:
                    for change in state.changes:
                        print(f"[{elapsed:6.1f} s] {change}", flush=True)
                    if elapsed >= next_line:
                        print(summary_line(state, elapsed), flush=True)
                        next_line = elapsed + 5.0
                state.changes.clear()
                self.stop.wait(0.2)
            return 0
        finally:
            if live is not None:
                live.stop()
            print(summary_line(state, time.monotonic() - self.started), flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="hddpg up",
        description="Run an experiment on this machine: a Zenoh router, the learner, the "
        "simulators and the evaluator as processes, with a live view.",
    )
    parser.add_argument("config", nargs="?", default=None, help="experiment file (TOML)")
    parser.add_argument("--run", default=None, metavar="ID", help="resume (or name) this run")
    parser.add_argument("--runs-dir", default=None, metavar="DIR", help="default: [run].dir")
    parser.add_argument(
        "--listen", default=DEFAULT_LISTEN, metavar="ENDPOINT", help=f"default {DEFAULT_LISTEN}"
    )
    parser.add_argument("--episodes", type=int, default=None, help="stop after N (global)")
    parser.add_argument("--sims", type=int, default=None, help="simulators (default [sim].count)")
    parser.add_argument("--grace-s", type=float, default=15.0, help="SIGTERM → SIGKILL wait")
    parser.add_argument("--no-view", action="store_true", help="plain progress lines")
    parser.add_argument("--log-level", default="INFO")
    parser.add_argument(
        "--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
        help="override one setting of CONFIG (TOML value; repeatable); kept in the run folder",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=None, help="= --set run.seed=N")
    return Up(parser.parse_args(argv)).run()


def stop_children(children: list[Child], grace_s: float) -> None:
    """SIGTERM the simulators and the evaluator, then the learner; SIGKILL stragglers."""
    first = [c for c in children if c.service != "learner"]
    last = [c for c in children if c.service == "learner"]
    for group, wait_s in ((first, grace_s), (last, max(grace_s, 60.0))):
        for c in group:
            c.signal(signal.SIGTERM)
        deadline = time.monotonic() + wait_s
        for c in group:
            if c.process is None:
                continue
            try:
                c.process.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.signal(signal.SIGKILL)
                c.process.wait()


if __name__ == "__main__":
    from hddpg.cli import run_entry

    raise SystemExit(run_entry(main))
