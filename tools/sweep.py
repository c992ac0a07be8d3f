"""``hddpg sweep CONFIG --seeds 0-4``: the runs of one arm, queued on this machine.

An *arm* is one experiment file plus ``--set`` overrides; a sweep runs it once per seed,
each run a plain ``hddpg up CONFIG --run <arm>-seed<k> --seed k --no-view`` child
(``--parallel`` of them at a time, each on a free port: ``--zenoh-listen auto``), then the
held-out tests of its final and best policies (``hddpg eval --checkpoint final`` and
``best``, ``--heldout`` episodes each: an arm is judged by its final policy, not its best
test), and then reports the arm with ``hddpg report --runs`` (final and best policy held
out, last five tests, the seed aggregate). It is resumable: what a sweep is lives in
``<runs>/sweeps/<arm>.json``, a second call with the same arm continues where the first
stopped — a run that reached its target is skipped, one that stopped early is resumed
with ``hddpg up --run`` (which verifies its checkpoints first) — and Ctrl-C stops every
child cleanly (each checkpoints on the way out).

    hddpg sweep configs/hddpg_approach_target.toml --seeds 0-4 --set agent.meta_double=true \\
        --episodes 1200 --parallel 2
    hddpg sweep ... --report-only      # the arm's report from what has run so far

The arm's name is ``--name`` or the config's stem plus the overrides (``--set
agent.meta_double=true`` → ``hddpg_approach_target-meta_double-true``); a sweep file
that names other overrides for the same arm is refused rather than mixed.
"""

from __future__ import annotations

import argparse
import json
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from hddpg.errors import ConfigError
from protocol.keys import validate_name
from runstore.folder import RunFolder, atomic_write_text
from tools.overview import newest_checkpoint


def parse_seeds(text: str) -> list[int]:
    """``"0-4"``, ``"0,2,7"`` or ``"0-2,9"`` → sorted distinct seeds; ConfigError otherwise."""
    seeds: set[int] = set()
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise ConfigError(f"--seeds: expected e.g. 0-4 or 0,2,7, got {text!r}")
        lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
        if hi < lo:
            raise ConfigError(f"--seeds: {part.strip()!r} runs backwards")
        seeds.update(range(lo, hi + 1))
    if len(seeds) > 100:
        raise ConfigError(f"--seeds: {len(seeds)} seeds; at most 100 in one sweep")
    return sorted(seeds)


def arm_name(config: Path, sets: Sequence[str]) -> str:
    """The config's stem and each override's last key and value, as one run-id-safe name."""
    parts = [config.stem]
    for s in sets:
        key, _, value = s.partition("=")
        parts.append(f"{key.rsplit('.', 1)[-1]}-{value.strip(chr(34) + chr(39))}")
    name = re.sub(r"[^A-Za-z0-9_-]+", "_", "-".join(parts)).strip("_-")
    return name[:80]


@dataclass
class Sweep:
    """What ``<runs>/sweeps/<arm>.json`` holds: enough to continue the sweep later."""

    arm: str
    config: str
    sets: list[str]
    seeds: list[int]
    episodes: int | None = None
    runs: list[str] = field(default_factory=list)

    def run_id(self, seed: int) -> str:
        return f"{self.arm}-seed{seed}"


def sweep_file(runs_dir: Path, arm: str) -> Path:
    return runs_dir / "sweeps" / f"{arm}.json"


def load_or_create(path: Path, wanted: Sweep) -> Sweep:
    """The saved sweep, extended by ``wanted``'s new seeds; refused when the arm's config
    or overrides differ from what the saved sweep ran."""
    if not path.exists():
        return wanted
    try:
        saved = Sweep(**json.loads(path.read_text()))
    except (ValueError, TypeError) as e:
        raise ConfigError(f"{path}: not a sweep file ({e})") from None
    if (saved.config, saved.sets) != (wanted.config, wanted.sets):
        raise ConfigError(
            f"sweep {saved.arm!r} ran {saved.config} with {saved.sets or 'no --set'}; "
            f"asked for {wanted.config} with {wanted.sets or 'no --set'} — pick another --name"
        )
    saved.seeds = sorted(set(saved.seeds) | set(wanted.seeds))
    saved.episodes = wanted.episodes or saved.episodes
    return saved


def run_state(folder: RunFolder) -> tuple[str, int, int | None]:
    """("new" | "finished" | "stopped", episodes done, target) of a run folder."""
    if not folder.exists():
        return "new", 0, None
    starts = folder.read_info().get("starts") or [{}]
    last = starts[-1] if isinstance(starts[-1], dict) else {}
    done, target = last.get("episodes_done"), last.get("episodes")
    if not isinstance(done, int):  # killed before it could count: its newest checkpoint's
        newest = newest_checkpoint(folder)
        done = newest[2].get("episodes", 0) if newest else 0
    if isinstance(target, int) and done >= target:
        return "finished", done, target
    return "stopped", done, target if isinstance(target, int) else None


Step = Callable[[], "list[str] | None"]
"""One command of a run's chain, decided when its turn comes (None: nothing to do)."""


def heldout_steps(
    run_id: str, runs_dir: Path, episodes: int, *, trained: bool, confirm: bool = False
) -> list[Step]:
    """``hddpg eval`` of the final and the best policy: each one not yet held out, or
    both when this sweep call trains the run further (its earlier figures are stale);
    the best policy only where a test saved one. ``confirm``: the final policy on the
    confirmation starts too (``hddpg eval --starts confirmation``)."""
    folder = RunFolder(runs_dir, run_id)

    def step(which: str, starts: str = "development") -> Step:
        def command() -> list[str] | None:
            done = folder.heldout_file(which, starts).exists() and not trained
            if episodes <= 0 or done:
                return None
            if which == "best" and not (folder.policies / "best.npz").is_file():
                print(f"sweep: {run_id} has no tested policy yet; best not held out", flush=True)
                return None
            return [
                sys.executable, "-m", "tools.cli", "eval", run_id, "--runs-dir",
                str(runs_dir), "--checkpoint", which, "--episodes", str(episodes),
                "--starts", starts,
            ]  # fmt: skip

        return command

    return [step("final"), step("best")] + ([step("final", "confirmation")] if confirm else [])


def up_command(sweep: Sweep, seed: int, runs_dir: Path, state: str) -> list[str]:
    """The ``hddpg up`` child of one seed: a new run, or a resume toward the target."""
    cmd = [sys.executable, "-m", "tools.cli", "up"]
    run_id = sweep.run_id(seed)
    if state == "new":
        cmd += [sweep.config, "--run", run_id, "--seed", str(seed)]
        for s in sweep.sets:
            cmd += ["--set", s]
    else:
        cmd += ["--run", run_id]
    if sweep.episodes:
        cmd += ["--episodes", str(sweep.episodes)]
    return [*cmd, "--runs-dir", str(runs_dir), "--zenoh-listen", "auto", "--no-view"]


@dataclass
class Chain:
    """One run's commands, run one after the other while each exits 0."""

    steps: list[Step]
    log: Path
    proc: subprocess.Popen[bytes] | None = None

    def next(self) -> bool:
        """Start the next step that has something to do; False when none is left."""
        while self.steps:
            command = self.steps.pop(0)()
            if command is not None:
                with self.log.open("ab") as out:
                    self.proc = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT)
                return True
        return False


class Queue:
    """At most ``parallel`` runs' chains at a time; Ctrl-C or SIGTERM stops them all
    cleanly (the running child gets SIGINT and checkpoints; nothing more is started)."""

    def __init__(self, parallel: int) -> None:
        self.parallel = parallel
        self.running: dict[str, Chain] = {}
        self.failed: list[str] = []
        self.stopping = False

    def stop(self, *_: object) -> None:
        self.stopping = True
        for chain in self.running.values():
            if chain.proc is not None:
                chain.proc.send_signal(signal.SIGINT)

    def reap(self) -> None:
        for run_id, chain in list(self.running.items()):
            rc = chain.proc.poll() if chain.proc is not None else 0
            if rc is None:
                continue
            if rc == 0 and not self.stopping and chain.next():
                continue
            del self.running[run_id]
            print(f"sweep: {run_id} done (exit {rc})", flush=True)
            if rc != 0 and not self.stopping:
                self.failed.append(run_id)

    def start(self, run_id: str, steps: list[Step], log: Path) -> None:
        while len(self.running) >= self.parallel and not self.stopping:
            self.reap()
            time.sleep(1.0)
        if self.stopping:
            return
        chain = Chain(list(steps), log)
        if chain.next():
            print(f"sweep: started {run_id} (log {log})", flush=True)
            self.running[run_id] = chain

    def wait(self) -> None:
        while self.running:
            self.reap()
            time.sleep(1.0)


def report(sweep: Sweep, runs_dir: Path, out: Path) -> int:
    """``hddpg report --runs`` over the arm's runs that have a folder."""
    present = [r for r in sweep.runs if RunFolder(runs_dir, r).exists()]
    if not present:
        print(f"sweep {sweep.arm}: no run has started yet; nothing to report")
        return 0
    from tools.report import main as report_main

    return report_main([str(runs_dir), "--runs", *present, "--by", "cell", "--out", str(out)])


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hddpg sweep",
        description="Run one arm (a config and its --set overrides) once per seed, "
        "--parallel at a time, resumable; then report the arm across its seeds.",
    )
    p.add_argument("config", type=Path, help="experiment file (TOML)")
    p.add_argument("--seeds", required=True, help="e.g. 0-4 or 0,2,7")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="TABLE.KEY=VALUE")
    p.add_argument("--episodes", type=int, default=None, help="target per run (default: config's)")
    p.add_argument("--parallel", type=int, default=1, help="runs at a time (default 1)")
    p.add_argument(
        "--heldout",
        type=int,
        default=100,
        help="held-out episodes for each run's final and best policy (default 100; 0: none)",
    )
    p.add_argument(
        "--confirm",
        action="store_true",
        help="also hold out each final policy on the confirmation starts (a seed namespace "
        "no arm was chosen on)",
    )
    p.add_argument("--name", default=None, help="arm name (default: config stem + overrides)")
    p.add_argument("--runs-dir", type=Path, default=Path("runs"), help="default: runs")
    p.add_argument("--report-only", action="store_true", help="report what has run; start nothing")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not args.config.is_file():
        raise ConfigError(f"sweep: no experiment file {args.config}")
    if args.parallel < 1 or (args.episodes is not None and args.episodes < 1):
        raise ConfigError("sweep: --parallel and --episodes must be >= 1")
    if args.heldout < 0:
        raise ConfigError("sweep: --heldout must be >= 0")
    for s in args.sets:
        if "=" not in s or "." not in s.partition("=")[0]:
            raise ConfigError(f"--set {s!r}: expected TABLE.KEY=VALUE")
    arm = args.name or arm_name(args.config, args.sets)
    validate_name(f"{arm}-seed0", "run")
    runs_dir: Path = args.runs_dir
    wanted = Sweep(arm, str(args.config), list(args.sets), parse_seeds(args.seeds), args.episodes)
    path = sweep_file(runs_dir, arm)
    sweep = load_or_create(path, wanted)
    sweep.runs = [sweep.run_id(s) for s in sweep.seeds]
    out = runs_dir / "sweeps" / f"{arm}-report"
    if args.report_only:
        return report(sweep, runs_dir, out)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(asdict(sweep), indent=2) + "\n")

    queue = Queue(args.parallel)
    signal.signal(signal.SIGINT, queue.stop)
    signal.signal(signal.SIGTERM, queue.stop)
    for seed in sweep.seeds:
        run_id = sweep.run_id(seed)
        state, done, target = run_state(RunFolder(runs_dir, run_id))
        if state == "finished" and (sweep.episodes is None or done >= sweep.episodes):
            print(f"sweep: {run_id} finished ({done} episodes)", flush=True)
            steps = heldout_steps(
                run_id, runs_dir, args.heldout, trained=False, confirm=args.confirm
            )
        else:
            if state == "stopped":
                print(f"sweep: {run_id} stopped at {done} of {target}; resuming", flush=True)
            up = up_command(sweep, seed, runs_dir, state)
            held = heldout_steps(run_id, runs_dir, args.heldout, trained=True, confirm=args.confirm)
            steps = [lambda up=up: up, *held]
        log = path.parent / f"{run_id}.up.log"
        queue.start(run_id, steps, log)
        if queue.stopping:
            break
    queue.wait()
    if queue.stopping:
        print(f"sweep {arm}: stopped; the same command continues it", flush=True)
        return 130
    rc = report(sweep, runs_dir, out)
    if queue.failed:
        print(f"sweep {arm}: {', '.join(queue.failed)} failed; see their .up.log in {path.parent}")
        return 1
    return rc
