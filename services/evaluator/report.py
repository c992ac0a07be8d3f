"""Table 5-2 and its figures, regenerated from committed results.

    hddpg report [docs/results] [--cells docs/results/cells.toml] [--out docs]

Reads each run folder that ``python -m services.evaluator.publish`` wrote
(``config.toml``, ``run.json``, ``eval.jsonl``, ``heldout-best.json``,
``training.json``) and the curated list of which
runs are which cell's seeds (``cells.toml``: A/B runs and runs of superseded defaults
are published too, but are not cells), then writes:

- ``<out>/TABLE_5_2.md``: the thesis's Table 5-2 beside ours in its own form (best
  10-episode test: reward ± std, success) and in a stricter one (the best policy's
  100-episode held-out test with a Wilson 95 % interval, mean steps, events; the episode
  at which a test first reached 80 %), how far each run got (episodes of its target,
  why it stopped, wall-clock: ``run.json``), how its training episodes ended in its
  first, best and last eighth (``training.json``: still learning at the end?), one row
  per seed and a verdict per cell, and the compute of all of them;
- ``<out>/img/report_<scenario>.png``: per scenario, compound success against episode
  for every algorithm and seed (the comparison), the share of training episodes ending
  in success by eighths of each run (``training.json``; 10-episode tests are ±15 %,
  an eighth of a run is hundreds of episodes), and h-DDPG's actors' skill curves
  (Fig 5.3) and compound success bars with the reward line and std band (Fig 5.5);
- ``<out>/img/report_incompetent.png`` when ``cells.toml`` names an ``[incompetent]``
  run and the same seed without the incompetent actor (§5.7): both runs' skills
  (Fig 5.6) and their compound success side by side (Fig 5.7), and a table line each.

Nothing here trains or tests: every number comes from the files, so the table and the
figures can be checked against them and rebuilt by anyone from a clone.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from hddpg.errors import ConfigError
from services.evaluator.heldout import wilson_interval
from services.evaluator.plots import draw_compound, draw_skills, read_eval_log

SCENARIOS = ("ApproachObject", "ApproachTarget", "DoorwayEscape")
ALGORITHMS = ("dqn", "ddpg", "hddpg")
LABELS = {"dqn": "DQN (4 fixed skills)", "ddpg": "DDPG (compound reward)", "hddpg": "h-DDPG"}
FIRST_SUCCESS = 0.8
INCOMPETENT = "incompetent"  # cells.toml's table naming the §5.7 run and its comparison
THESIS_EPISODES = 10  # each Table 5-2 figure is one 10-episode test

# Thesis Table 5-2 (§5.8): best performance over 10 test episodes, random start poses.
# (reward mean, reward std, success rate)
THESIS: dict[tuple[str, str], tuple[float, float, float]] = {
    ("dqn", "ApproachObject"): (5.34, 5.17, 0.8),
    ("dqn", "ApproachTarget"): (3.91, 5.78, 0.7),
    ("dqn", "DoorwayEscape"): (2.03, 5.38, 0.5),
    ("ddpg", "ApproachObject"): (-0.97, 6.21, 0.3),
    ("ddpg", "ApproachTarget"): (-3.45, 4.05, 0.1),
    ("ddpg", "DoorwayEscape"): (-4.03, 3.80, 0.1),
    ("hddpg", "ApproachObject"): (9.88, 0.74, 1.0),
    ("hddpg", "ApproachTarget"): (8.86, 0.90, 1.0),
    ("hddpg", "DoorwayEscape"): (7.73, 2.01, 0.9),
}


@dataclass(frozen=True)
class RunSummary:
    """What one published run shows: its best test, when it first passed 80 %, held-out."""

    run: str
    algorithm: str
    scenario: str
    seed: int
    episodes: int  # the last tested global episode
    best: dict[str, Any] | None  # the best compound test (success, then reward)
    first_80: int | None  # global episode of the first test at >= 80 % success
    heldout: dict[str, Any] | None  # heldout-best.json
    starts: list[dict[str, Any]] = field(repr=False, default_factory=list)  # run.json's
    training: dict[str, Any] | None = None  # training.json: training episodes' ends
    compound: list[dict[str, Any]] = field(repr=False, default_factory=list)
    basic: list[dict[str, Any]] = field(repr=False, default_factory=list)


def summarise(folder: Path) -> RunSummary:
    """Read one ``docs/results/<run>/`` folder."""
    config_path = folder / "config.toml"
    if not config_path.is_file():
        raise ConfigError(f"report: {config_path} does not exist (publish the run first)")
    config = tomllib.loads(config_path.read_text())
    results = read_eval_log(folder / "eval.jsonl")
    compound = [r for r in results if r.get("kind") == "compound"]
    basic = [r for r in results if r.get("kind") == "basic"]
    best = max(compound, key=lambda r: (r["success_rate"], r["reward_mean"]), default=None)
    first = next((r for r in compound if r["success_rate"] >= FIRST_SUCCESS), None)
    heldout_path = folder / "heldout-best.json"
    return RunSummary(
        run=folder.name,
        algorithm=config["agent"]["algorithm"],
        scenario=config["env"]["scenario"],
        seed=int(config.get("run", {}).get("seed", 0)),
        episodes=max((r["global_episode"] for r in results), default=0),
        best=best,
        first_80=None if first is None else first["global_episode"],
        heldout=_json_or_none(heldout_path),
        starts=_starts(folder / "run.json"),
        training=_json_or_none(folder / "training.json"),
        compound=compound,
        basic=basic,
    )


def _json_or_none(path: Path) -> Any:
    return json.loads(path.read_text()) if path.is_file() else None


def _starts(path: Path) -> list[dict[str, Any]]:
    """``run.json``'s start records (``hddpg up`` writes one per start or resume)."""
    starts = (_json_or_none(path) or {}).get("starts", [])
    return [s for s in starts if isinstance(s, dict)]


def _training_parts(s: RunSummary) -> list[dict[str, Any]]:
    """``training.json``'s eighths of the run ([] when the run kept no TensorBoard files)."""
    parts: list[dict[str, Any]] = (s.training or {}).get("parts", [])
    return parts


def wall_clock_s(s: RunSummary) -> tuple[float, bool]:
    """Seconds the run's starts ran, and whether that is exact: a start without a
    recorded stop (an ``hddpg up`` older than the stop record, or one killed) counts up
    to the last test result written before the next start, a lower bound."""
    tests = [float(r.get("time_s", 0.0)) for r in s.compound + s.basic]
    total, exact = 0.0, True
    for i, start in enumerate(s.starts):
        began = float(start.get("time", 0.0))
        if "stopped" in start:
            total += max(0.0, float(start["stopped"]) - began)
            continue
        exact = False
        until = float(s.starts[i + 1].get("time", math.inf)) if i + 1 < len(s.starts) else math.inf
        total += max((t - began for t in tests if began <= t < until), default=0.0)
    return total, exact


def _reached_cell(s: RunSummary) -> str:
    """Episodes reached of the last start's target, how the run ended, its wall-clock."""
    if not s.starts:
        return f"{s.episodes} (no run.json)"
    last = s.starts[-1]
    seconds, exact = wall_clock_s(s)
    if "episodes_done" in last:
        reached = f"{last['episodes_done']} of {last.get('episodes', '?')} ({last.get('why')})"
    else:
        reached = f"≥ {s.episodes} of {last.get('episodes', '?')} (no stop record)"
    return f"{reached}; {'' if exact else '≥ '}{seconds / 60:.0f} min"


def _training_curve(s: RunSummary) -> tuple[list[float], list[float]]:
    """Training success by eighths of the run, each eighth at its middle episode."""
    parts = _training_parts(s)
    return [sum(p["global_episodes"]) / 2 for p in parts], [p["success"] for p in parts]


def _first_cell(s: RunSummary) -> str:
    return "never" if s.first_80 is None else f"ep. {s.first_80}"


def _training_cell(s: RunSummary) -> str:
    """Training success (and crashes) in the run's first and last eighth: still learning?"""
    parts = _training_parts(s)
    if not parts:
        return "—"
    first, last = parts[0], parts[-1]
    return (
        f"{100 * first['success']:.0f} → {100 * max(p['success'] for p in parts):.0f} (best) "
        f"→ {100 * last['success']:.0f} %; crash {100 * first['crash']:.0f} → "
        f"{100 * last['crash']:.0f} %"
    )


Cells = dict[tuple[str, str], list[str]]


def read_cells(path: Path) -> tuple[Cells, tuple[str, str] | None]:
    """``cells.toml``: ``[<algorithm>] <Scenario> = ["run", ...]`` — each cell's seeds —
    and ``[incompetent] run = "…", against = "…"``: the §5.7 run and the run it is compared
    with (same seed, no incompetent actor), None when absent."""
    if not path.is_file():
        raise ConfigError(f"report: no cell list {path}")
    raw = tomllib.loads(path.read_text())
    incompetent = _incompetent_pair(raw.pop(INCOMPETENT, None), path)
    cells: Cells = {}
    for algorithm, scenarios in raw.items():
        if algorithm not in ALGORITHMS or not isinstance(scenarios, dict):
            raise ConfigError(f"{path}: [{algorithm}] is not one of {', '.join(ALGORITHMS)}")
        for scenario, runs in scenarios.items():
            if scenario not in SCENARIOS:
                raise ConfigError(f"{path}: {algorithm}.{scenario} is not a Table 5-2 scenario")
            if not isinstance(runs, list) or not all(isinstance(r, str) for r in runs):
                raise ConfigError(f"{path}: {algorithm}.{scenario} must be a list of run ids")
            cells[(algorithm, scenario)] = runs
    return cells, incompetent


def _incompetent_pair(table: Any, path: Path) -> tuple[str, str] | None:
    """The ``[incompetent]`` table's (run, against), checked; None when absent."""
    if table is None:
        return None
    pair = (table.get("run"), table.get("against")) if isinstance(table, dict) else None
    if pair is None or not all(isinstance(r, str) for r in pair) or len(table) != 2:
        raise ConfigError(f'{path}: [{INCOMPETENT}] must be run = "<run>", against = "<run>"')
    return pair[0], pair[1]


def verdict(ours: tuple[float, float], thesis_success: float) -> str:
    """Ours within, above or below the thesis: the thesis's success comes from one
    10-episode test, so it carries its own Wilson 95 % interval (10/10 → 72–100 %);
    ``ours`` is our interval. Overlapping intervals are "within"."""
    low, high = wilson_interval(round(thesis_success * THESIS_EPISODES), THESIS_EPISODES)
    if ours[1] < low:
        return "below"
    return "above" if ours[0] > high else "within"


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def _best_cell(s: RunSummary) -> str:
    if s.best is None:
        return "no test"
    b = s.best
    return (
        f"{b['reward_mean']:.2f} ± {b['reward_std']:.2f}, {_pct(b['success_rate'])}"
        f" (ep. {b['global_episode']})"
    )


def _heldout_cell(s: RunSummary) -> str:
    h = s.heldout
    if h is None:
        return "not run"
    low, high = h["success_wilson95"]
    events = ", ".join(f"{n} {k}" for k, n in sorted(h["events"].items(), key=lambda kv: -kv[1]))
    return (
        f"**{_pct(h['success_rate'])}** [{100 * low:.0f}, {100 * high:.0f}], "
        f"{h['reward_mean']:.2f} ± {h['reward_std']:.2f}, {h['steps_mean']:.1f} steps; {events}"
    )


def table_markdown(summaries: dict[tuple[str, str], list[RunSummary]]) -> str:
    """Table 5-2, thesis beside ours, one row per seed; cells without runs say so."""
    lines = [
        "| scenario | algorithm | thesis (best 10-ep test) | run (seed) | episodes reached; "
        "wall-clock | "
        "ours: best 10-ep test | first test ≥ 80 % | ours: held-out, best policy "
        "(100 episodes, Wilson 95 %) | training success, first → best → last eighth | "
        "vs thesis |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scenario in SCENARIOS:
        for algorithm in ALGORITHMS:
            mean, std, success = THESIS[(algorithm, scenario)]
            thesis = f"{mean:.2f} ± {std:.2f}, {_pct(success)}"
            runs = summaries.get((algorithm, scenario), [])
            if not runs:
                lines.append(
                    f"| {scenario} | {LABELS[algorithm]} | {thesis} | not run yet | | | | | | |"
                )
                continue
            for s in runs:
                h = s.heldout
                if h is not None:
                    ours = tuple(h["success_wilson95"])
                else:  # no held-out test: the best 10-episode test's own interval
                    k = round((s.best or {}).get("success_rate", 0.0) * THESIS_EPISODES)
                    ours = wilson_interval(k, THESIS_EPISODES)
                lines.append(
                    f"| {scenario} | {LABELS[algorithm]} | {thesis} | {s.run} ({s.seed}) | "
                    f"{_reached_cell(s)} | {_best_cell(s)} | {_first_cell(s)} | "
                    f"{_heldout_cell(s)} | {_training_cell(s)} | {verdict(ours, success)} |"
                )
    every = [s for runs in summaries.values() for s in runs]
    hours = sum(wall_clock_s(s)[0] for s in every) / 3600
    lines.append(
        f"\nCompute: {len(every)} runs, {hours:.1f} h of wall-clock in all (the sum of each "
        "run's starts in its run.json; the machine is in docs/REPRODUCTION.md § 4).\n"
    )
    return "\n".join(lines)


_COLOURS = {"dqn": "tab:orange", "ddpg": "tab:red", "hddpg": "tab:green"}
_DASHES = ("-", "--", ":", "-.")


def plot_scenario(scenario: str, runs: list[RunSummary], out: Path) -> Path | None:
    """Comparison (success vs episode, every algorithm and seed), h-DDPG's skills
    (Fig 5.3) and its compound bars with reward ± std (Fig 5.5), one seed per column."""
    if not runs:
        return None
    hddpg = [s for s in runs if s.algorithm == "hddpg"]
    cols = max(1, len(hddpg))
    fig = plt.figure(figsize=(max(8.0, 4.4 * cols), 13.5))
    grid = fig.add_gridspec(4, cols)
    compare, training = fig.add_subplot(grid[0, :]), fig.add_subplot(grid[1, :])
    seen: dict[str, int] = {}
    for s in runs:
        nth = seen[s.algorithm] = seen.get(s.algorithm, -1) + 1
        style = {"color": _COLOURS[s.algorithm], "linestyle": _DASHES[nth % len(_DASHES)],
                 "label": f"{LABELS[s.algorithm]}: {s.run} (seed {s.seed})"}  # fmt: skip
        x = [r["global_episode"] for r in s.compound]
        compare.plot(x, [r["success_rate"] for r in s.compound], marker="o", ms=3, lw=1.2,
                     alpha=0.85, **style)  # fmt: skip
        middles, successes = _training_curve(s)
        if middles:
            training.plot(middles, successes, marker="s", ms=4, lw=1.5, **style)
    labels = {compare: "compound success (10-episode tests)",
              training: "training episodes ending in success\n(by eighths of the run)"}  # fmt: skip
    for ax, what in labels.items():
        ax.set_ylim(-0.03, 1.03)
        ax.set_ylabel(what, fontsize=9)
        ax.grid(alpha=0.3)
    compare.set_title(f"{scenario}: every algorithm and seed", fontsize=10)
    compare.legend(fontsize=7, loc="upper left")
    training.set_xlabel("global training episode")
    for col, s in enumerate(hddpg):
        skills, compound = fig.add_subplot(grid[2, col]), fig.add_subplot(grid[3, col])
        if s.basic:
            draw_skills(skills, s.basic, legend_columns=2)
            skills.set_ylim(-0.03, 1.05)
        skills.set_title(f"{s.run}: h-DDPG skills (Fig 5.3)", fontsize=9)
        if s.compound:
            draw_compound(compound, s.compound)
        compound.set_title(f"{s.run}: compound (Fig 5.5)", fontsize=9)
        compound.set_xlabel("global training episode")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def incompetent_markdown(runs: tuple[RunSummary, RunSummary]) -> str:
    """One line per run of the §5.7 comparison: best test, first ≥ 80 %, held out."""
    lines = [
        "\n§5.7, the incompetent actor (Fig 5.6/5.7), against the same seed without it:\n",
        "| run (seed) | actors | episodes reached; wall-clock | best 10-ep test | "
        "first test ≥ 80 % | held-out, best policy | training success |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in runs:
        actors = len(s.basic[-1]["actor_reward_per_action"]) if s.basic else "?"
        lines.append(
            f"| {s.run} ({s.seed}) | {actors} | {_reached_cell(s)} | {_best_cell(s)} "
            f"| {_first_cell(s)} "
            f"| {_heldout_cell(s)} | {_training_cell(s)} |"
        )
    return "\n".join(lines) + "\n"


def plot_incompetent(runs: tuple[RunSummary, RunSummary], out: Path) -> Path:
    """§5.7: each run's skills (Fig 5.6: the competent ones unaffected) and both runs'
    compound success, tests and training eighths (Fig 5.7: the meta critic unaffected)."""
    fig, axes = plt.subplots(3, 1, figsize=(9.0, 11.0))
    for ax, s in zip(axes[:2], runs, strict=True):
        if s.basic:
            draw_skills(ax, s.basic, legend_columns=3)
            ax.set_ylim(-0.03, 1.05)
        ax.set_title(f"{s.run}: skills, reward per action (Fig 5.6)", fontsize=9)
    compare = axes[2]
    for s, colour in zip(runs, ("tab:purple", "tab:green"), strict=True):
        x = [r["global_episode"] for r in s.compound]
        compare.plot(x, [r["success_rate"] for r in s.compound], color=colour, marker="o",
                     ms=3, lw=1.0, alpha=0.7, label=f"{s.run}: 10-episode tests")  # fmt: skip
        middles, successes = _training_curve(s)
        if middles:
            compare.plot(middles, successes, color=colour, marker="s", lw=2.0,
                         linestyle="--", label=f"{s.run}: training, by eighths")  # fmt: skip
    compare.set_ylim(-0.03, 1.03)
    compare.set_ylabel("compound success")
    compare.set_xlabel("global training episode")
    compare.set_title("compound task with and without the incompetent actor (Fig 5.7)", fontsize=9)
    compare.grid(alpha=0.3)
    compare.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def build(results: Path, cells_path: Path, out: Path) -> list[Path]:
    """Write the table and every scenario figure; the paths written."""
    cells, pair = read_cells(cells_path)
    summaries: dict[tuple[str, str], list[RunSummary]] = {}
    for key, run_ids in cells.items():
        summaries[key] = [summarise(results / run) for run in run_ids]
        for s in summaries[key]:
            if (s.algorithm, s.scenario) != key:
                raise ConfigError(
                    f"{cells_path}: {s.run} is {s.algorithm} on {s.scenario}, listed as {key}"
                )
    written = []
    table = out / "TABLE_5_2.md"
    out.mkdir(parents=True, exist_ok=True)
    pictures = [
        f"- {s.run}: [{s.algorithm}, {s.scenario}, seed {s.seed}]"
        f"({os.path.relpath(results / s.run / 'heldout-best.png', out)})"
        for runs in summaries.values()
        for s in runs
        if (results / s.run / "heldout-best.png").is_file()
    ]
    incompetent = (
        None if pair is None else (summarise(results / pair[0]), summarise(results / pair[1]))
    )
    table.write_text(
        "<!-- written by `hddpg report` from docs/results; do not edit by hand -->\n\n"
        + table_markdown(summaries)
        + (incompetent_markdown(incompetent) if incompetent else "")
        + ("\nTrajectories of each run's best policy (held-out starts):\n\n" if pictures else "")
        + "".join(line + "\n" for line in pictures)
    )
    written.append(table)
    if incompetent is not None:
        written.append(plot_incompetent(incompetent, out / "img" / "report_incompetent.png"))
    for scenario in SCENARIOS:
        runs = [s for a in ALGORITHMS for s in summaries.get((a, scenario), [])]
        png = plot_scenario(scenario, runs, out / "img" / f"report_{scenario}.png")
        if png is not None:
            written.append(png)
    return written


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="hddpg report", description=__doc__.split("\n\n")[0])
    p.add_argument("results", nargs="?", type=Path, default=Path("docs/results"),
                   help="folder of published runs (default docs/results)")  # fmt: skip
    p.add_argument("--cells", type=Path, default=None, help="default: RESULTS/cells.toml")
    p.add_argument("--out", type=Path, default=Path("docs"),
                   help="where TABLE_5_2.md and img/ are written (default docs: the committed "
                   "report is rewritten in place)")  # fmt: skip
    args = p.parse_args(argv)
    if not args.results.is_dir():
        raise ConfigError(f"report: {args.results} is not a folder")
    for path in build(args.results, args.cells or args.results / "cells.toml", args.out):
        print(path)
    return 0
