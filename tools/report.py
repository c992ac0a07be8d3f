"""Table 5-2 and its figures, regenerated from run folders.

    hddpg report [RESULTS] [--cells RESULTS/cells.toml] [--out report]
    hddpg report [RUNS_DIR] --runs RUN [RUN ...] [--by config|cell] [--out report]

The first form reads the published run folders (``python -m tools.publish``
writes them: ``config.toml``, ``run.json``, ``eval.jsonl``, ``heldout-*.json``,
``training.json``) that ``cells.toml`` lists as each cell's seeds (A/B runs and runs of
superseded defaults are published too, but are not cells). The second takes any runs —
run ids under RUNS_DIR (default ``runs``) or folder paths — and groups them by algorithm,
scenario and configuration (every setting but ``[run]``'s; ``--by cell``: algorithm and
scenario only), so a user's own seeds need no cells.toml. Both write, under ``--out``
(default ``report/``, never docs/ unless asked):

- ``TABLE_5_2.md``: one row per seed: the thesis's Table 5-2 figure beside ours in its
  form (best 10-episode test) and in stricter ones — the mean of the last five tests,
  the best policy's and the final policy's 100-episode held-out tests with Wilson 95 %
  intervals, the episode at which a test first reached 80 %, how far the run got
  (``run.json``), how its training episodes ended by eighths (``training.json``), the
  commits it ran at (``run.json``'s provenance), and a verdict: **meets** when the best
  policy's held-out success is at most 10 pp below the thesis's figure, otherwise
  **below**, by how much. Then per cell group (the seeds of one algorithm on one
  scenario) the IQM and mean of held-out success with stratified-bootstrap 95 %
  intervals, the same across scenarios, and the probability that h-DDPG beats each
  baseline (``stats.py``);
- ``img/report_<scenario>.png``, ``img/report_profile.png`` (performance profiles) and,
  when cells.toml names an ``[incompetent]`` pair (§5.7), ``img/report_incompetent.png``
  with its table lines.

Nothing here trains or tests: every number comes from the files, so the table and the
figures can be checked against them and rebuilt by anyone from a clone.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hddpg import stats
from hddpg.errors import ConfigError
from services.evaluator.plots import read_eval_log
from tools import report_figures
from tools.report_figures import LABELS

SCENARIOS = ("ApproachObject", "ApproachTarget", "DoorwayEscape")
ALGORITHMS = ("dqn", "ddpg", "hddpg")  # Table 5-2's rows, in its order
PROPOSED = "hddpg"  # the thesis's own method: the row every other is compared with
FIRST_SUCCESS = 0.8
MEETS_WITHIN = 0.10  # held-out success at most 10 pp below the thesis's figure meets it
LAST_TESTS = 5
INCOMPETENT = "incompetent"  # cells.toml's table naming the §5.7 run and its comparison
BOOTSTRAP_REPS = 2000
BOOTSTRAP_SEED = 0
FINAL_FILES = ("heldout-final.json", "heldout-latest.json")  # the newest policy first
CONFIRMATION_FILE = "heldout-final-confirmation.json"  # `hddpg eval --starts confirmation`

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
    """What one run folder shows: its tests, when it first passed 80 %, held-out tests."""

    run: str
    algorithm: str
    scenario: str
    seed: int
    episodes: int  # the last tested global episode
    best: dict[str, Any] | None  # the best compound test (success, then reward)
    first_80: int | None  # global episode of the first test at >= 80 % success
    heldout: dict[str, Any] | None  # heldout-best.json
    final: dict[str, Any] | None = None  # heldout-final.json, else heldout-latest.json
    confirmation: dict[str, Any] | None = None  # heldout-final-confirmation.json
    starts: list[dict[str, Any]] = field(repr=False, default_factory=list)  # run.json's
    training: dict[str, Any] | None = None  # training.json: training episodes' ends
    compound: list[dict[str, Any]] = field(repr=False, default_factory=list)
    basic: list[dict[str, Any]] = field(repr=False, default_factory=list)
    settings: dict[str, Any] = field(repr=False, default_factory=dict)  # config but [run]
    folder: Path = field(repr=False, default_factory=Path)

    def training_parts(self) -> list[dict[str, Any]]:
        """``training.json``'s eighths of the run ([] when it kept no TensorBoard files)."""
        parts: list[dict[str, Any]] = (self.training or {}).get("parts", [])
        return parts


def summarise(folder: Path) -> RunSummary:
    """Read one run folder (published or not)."""
    config_path = folder / "config.toml"
    if not config_path.is_file():
        raise ConfigError(f"report: {config_path} does not exist (publish the run first)")
    config = tomllib.loads(config_path.read_text())
    results = read_eval_log(folder / "eval.jsonl")
    compound = [r for r in results if r.get("kind") == "compound"]
    basic = [r for r in results if r.get("kind") == "basic"]
    best = max(compound, key=lambda r: (r["success_rate"], r["reward_mean"]), default=None)
    first = next((r for r in compound if r["success_rate"] >= FIRST_SUCCESS), None)
    final = next((_json_or_none(folder / f) for f in FINAL_FILES if (folder / f).is_file()), None)
    heldout = _json_or_none(folder / "heldout-best.json")
    if final is None and heldout is not None and compound and _same_test(heldout, compound[-1]):
        final = {**heldout, "checkpoint": "latest"}  # the best test was the latest: one policy
    return RunSummary(
        run=folder.name,
        algorithm=config["agent"]["algorithm"],
        scenario=config["env"]["scenario"],
        seed=int(config.get("run", {}).get("seed", 0)),
        episodes=max((r["global_episode"] for r in results), default=0),
        best=best,
        first_80=None if first is None else first["global_episode"],
        heldout=heldout,
        final=final,
        confirmation=_json_or_none(folder / CONFIRMATION_FILE),
        starts=_starts(folder / "run.json"),
        training=_training(folder),
        compound=compound,
        basic=basic,
        settings={k: v for k, v in config.items() if k not in ("run", "zenoh")},
        folder=folder,
    )


def _training(folder: Path) -> dict[str, Any] | None:
    """A published run's ``training.json``, else the same table from the folder's ``tb/``
    (a run folder reported where it ran: ``hddpg sweep``)."""
    published = _json_or_none(folder / "training.json")
    if published is not None or not (folder / "tb").is_dir():
        return published
    from tools.outcomes import run_outcomes

    return run_outcomes(folder)


def _same_test(heldout: dict[str, Any], test: dict[str, Any]) -> bool:
    """Whether the held-out policy is that of ``test`` (the keeper saved both from it)."""
    policy = heldout.get("policy") or {}
    return all(
        policy.get(k) is not None and policy.get(k) == test.get(k)
        for k in ("global_episode", "weights_version")
    )


def _json_or_none(path: Path) -> Any:
    return json.loads(path.read_text()) if path.is_file() else None


def _starts(path: Path) -> list[dict[str, Any]]:
    """``run.json``'s start records (``hddpg up`` writes one per start or resume)."""
    starts = (_json_or_none(path) or {}).get("starts", [])
    return [s for s in starts if isinstance(s, dict)]


@dataclass
class Group:
    """The seeds of one algorithm on one scenario (one Table 5-2 cell); ``variant`` names
    the settings that set it apart from other groups of the same cell (``--runs``)."""

    algorithm: str
    scenario: str
    runs: list[RunSummary]
    variant: str = ""

    def title(self) -> str:
        name = report_figures.label(self.algorithm)
        return f"{name} [{self.variant}]" if self.variant else name

    def heldout_successes(self, which: str) -> list[float]:
        """Each seed's held-out success of its ``best`` or ``final`` policy, or of its final
        policy on the ``confirmation`` starts, where tested."""
        pick = {"best": lambda s: s.heldout, "final": lambda s: s.final,
                "confirmation": lambda s: s.confirmation}[which]  # fmt: skip
        tests = [pick(s) for s in self.runs]
        return [float(h["success_rate"]) for h in tests if h is not None]


# -- the per-seed cells ------------------------------------------------------------------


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


def commits_cell(s: RunSummary) -> str:
    """The commit each start ran at (``run.json``'s ``provenance``; "—" for a start that
    predates the record), "+dirty" where the work tree had changes, repeats merged."""
    seen: list[str] = []
    for start in s.starts:
        prov = start.get("provenance")
        prov = prov if isinstance(prov, dict) else {}
        commit = prov.get("commit")
        label = "—"
        if isinstance(commit, str) and commit:
            label = commit[:7] + ("+dirty" if prov.get("dirty") is True else "")
        if not seen or seen[-1] != label:
            seen.append(label)
    return ", ".join(seen) or "—"


def _first_cell(s: RunSummary) -> str:
    return "never" if s.first_80 is None else f"ep. {s.first_80}"


def _training_cell(s: RunSummary) -> str:
    """Training success (and crashes) in the first, best and last eighth of the episodes
    ``training.json`` covers — named, since a resumed run's may cover only its resumption."""
    parts = s.training_parts()
    if not parts:
        return "—"
    first, last = parts[0], parts[-1]
    return (
        f"ep. {first['global_episodes'][0]}–{last['global_episodes'][1]}: "
        f"{100 * first['success']:.0f} → {100 * max(p['success'] for p in parts):.0f} (best) "
        f"→ {100 * last['success']:.0f} %; crash {100 * first['crash']:.0f} → "
        f"{100 * last['crash']:.0f} %"
    )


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


def last_tests_cell(s: RunSummary, n: int = LAST_TESTS) -> str:
    """Mean success of the last ``n`` compound tests: where training ended, not its peak."""
    tests = s.compound[-n:]
    if not tests:
        return "no test"
    rate = float(np.mean([r["success_rate"] for r in tests]))
    span = f"ep. {tests[0]['global_episode']}–{tests[-1]['global_episode']}"
    return f"{_pct(rate)} ({span}{'' if len(tests) == n else f', {len(tests)} tests'})"


def _policy_name(h: dict[str, Any]) -> str:
    """Which policy a held-out file tested: the tested policy's episode or the checkpoint."""
    policy = h.get("policy") or {}
    if "global_episode" in policy:
        return f"policy of ep. {policy['global_episode']}"
    if "checkpoint" in policy:
        return f"ckpt {policy['checkpoint']}"
    return "policy unnamed"


def _heldout_text(h: dict[str, Any], *, events: bool) -> str:
    low, high = h["success_wilson95"]
    text = (
        f"**{_pct(h['success_rate'])}** [{100 * low:.0f}, {100 * high:.0f}] "
        f"({_policy_name(h)}, {h['episodes']} episodes)"
    )
    if events:
        ranked = sorted(h["events"].items(), key=lambda kv: -kv[1])
        kinds = ", ".join(f"{n} {k}" for k, n in ranked)
        text += (
            f", {h['reward_mean']:.2f} ± {h['reward_std']:.2f}, "
            f"{h['steps_mean']:.1f} steps; {kinds}"
        )
    return text


def _heldout_cell(s: RunSummary) -> str:
    return "— (not run)" if s.heldout is None else _heldout_text(s.heldout, events=True)


def final_cell(s: RunSummary) -> str:
    """The newest policy held out: ``--checkpoint final`` (the learner's last checkpoint)
    where run, else the latest test's policy; "— (not run)" where neither was."""
    if s.final is None:
        return "— (not run)"
    which = "final checkpoint" if s.final.get("checkpoint") == "final" else "latest tested"
    if s.heldout is not None and s.final.get("policy") == s.heldout.get("policy"):
        which += " (= the best)"
    text = f"{which}: {_heldout_text(s.final, events=False)}"
    if s.confirmation is not None:
        text += f"; confirmation starts: {_heldout_text(s.confirmation, events=False)}"
    return text


def verdict(ours: float, thesis_success: float) -> str:
    """ "meets" when our held-out success is at most ``MEETS_WITHIN`` below the thesis's
    figure (or above it), "below" otherwise. Compared in whole percentage points, so
    70 % against the thesis's 80 % meets (0.8 - 0.1 is 0.7000000000000001 in floats)."""
    gap = round(100 * ours) - round(100 * thesis_success)
    return "meets" if gap >= -round(100 * MEETS_WITHIN) else "below"


def _verdict_cell(ours: float | None, thesis_success: float) -> str:
    if ours is None:
        return "no held-out test"
    gap = round(100 * ours) - round(100 * thesis_success)
    return f"**{verdict(ours, thesis_success)}** ({gap:+d} pp)"


# -- tables ------------------------------------------------------------------------------


def _thesis_cell(algorithm: str, scenario: str) -> tuple[str, float | None]:
    if (algorithm, scenario) not in THESIS:
        return "—", None
    mean, std, success = THESIS[(algorithm, scenario)]
    return f"{mean:.2f} ± {std:.2f}, {_pct(success)}", success


def table_markdown(groups: Sequence[Group], *, empty_cells: bool) -> str:
    """One row per seed, thesis beside ours; with ``empty_cells``, cells without runs
    are listed as such, not dropped."""
    lines = [
        "Verdict: **meets** when the best policy's held-out success is at most "
        f"{round(100 * MEETS_WITHIN)} pp below the thesis's figure (or above it), otherwise "
        "**below**; the gap in percentage points beside it, the Wilson intervals in the "
        "held-out columns. The final policy is the learner's last checkpoint where "
        '`hddpg eval --checkpoint final` ran, else the latest test\'s policy; "— (not run)" '
        "where neither was held out.\n",
        "| scenario | algorithm | thesis (best 10-ep test) | run (seed) | commit(s) | "
        "episodes reached; wall-clock | ours: best 10-ep test | mean of the last 5 tests | "
        "first test ≥ 80 % | held-out, best policy (Wilson 95 %) | held-out, final policy | "
        "training success, first → best → last eighth | vs thesis (best policy held out) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    have = {(g.algorithm, g.scenario) for g in groups}
    empty = [Group(a, sc, []) for sc in SCENARIOS for a in ALGORITHMS if (a, sc) not in have]
    for g in _ordered([*groups, *(empty if empty_cells else [])]):
        thesis, success = _thesis_cell(g.algorithm, g.scenario)
        if not g.runs:
            lines.append(f"| {g.scenario} | {g.title()} | {thesis} | not run yet |" + " |" * 9)
        for s in g.runs:
            held = None if s.heldout is None else float(s.heldout["success_rate"])
            judged = "—" if success is None else _verdict_cell(held, success)
            lines.append(
                f"| {g.scenario} | {g.title()} | {thesis} | {s.run} ({s.seed}) | "
                f"{commits_cell(s)} | {_reached_cell(s)} | {_best_cell(s)} | "
                f"{last_tests_cell(s)} | {_first_cell(s)} | {_heldout_cell(s)} | "
                f"{final_cell(s)} | {_training_cell(s)} | {judged} |"
            )
    every = [s for g in groups for s in g.runs]
    hours = sum(wall_clock_s(s)[0] for s in every) / 3600
    lines.append(
        f"\nCompute: {len(every)} runs, {hours:.1f} h of wall-clock in all (the sum of each "
        "run's starts in its run.json).\n"
    )
    return "\n".join(lines)


def _ordered(groups: Sequence[Group]) -> list[Group]:
    """Scenario by scenario, DQN, DDPG, h-DDPG, then any other algorithm."""
    order = {a: i for i, a in enumerate(ALGORITHMS)}
    scen = {sc: i for i, sc in enumerate(SCENARIOS)}
    return sorted(
        groups,
        key=lambda g: (scen.get(g.scenario, 99), g.scenario, order.get(g.algorithm, 99), g.variant),
    )


def _interval_text(scores: list[float], aggregate: Any) -> str:
    """``aggregate`` of the seeds' scores with its stratified-bootstrap 95 % interval."""
    if len(scores) == 1:
        return f"{_pct(scores[0])} (1 seed: no interval)"
    point, lo, hi = stats.aggregate_ci(
        scores, aggregate, np.random.default_rng(BOOTSTRAP_SEED), reps=BOOTSTRAP_REPS
    )
    return f"{_pct(point)} [{100 * lo:.0f}, {100 * hi:.0f}]"


def _final_aggregate(g: Group) -> str:
    finals = g.heldout_successes("final")
    if len(finals) < len(g.runs):
        return f"— ({len(finals)} of {len(g.runs)} seeds held out)"
    text = f"{_interval_text(finals, stats.iqm)}; mean {_interval_text(finals, stats.mean)}"
    confirmed = g.heldout_successes("confirmation")
    if confirmed:
        text += (f"; on the confirmation starts ({len(confirmed)} of {len(g.runs)} seeds): "
                 f"IQM {_interval_text(confirmed, stats.iqm)}")  # fmt: skip
    return text


def aggregate_markdown(groups: Sequence[Group]) -> str:
    """Per cell group, then per algorithm across scenarios: IQM and mean of held-out
    success with stratified-bootstrap intervals, and P(h-DDPG > each baseline)."""
    lines = [
        "\nSeeds aggregated (Agarwal et al. 2021; hddpg/stats.py): interquartile "
        "mean (IQM) and mean of held-out success across a cell's seeds, with percentile 95 % "
        f"intervals from {BOOTSTRAP_REPS} stratified bootstrap resamples (seeds drawn with "
        f"replacement within each scenario; numpy Generator seed {BOOTSTRAP_SEED}). With "
        "fewer than four seeds the IQM cuts nothing and equals the mean. Verdict: the IQM "
        "of the best policies' held-out success against the thesis's figure, by the rule "
        "above.\n",
        "| scenario | algorithm | seeds | held-out best policy, per seed | IQM [95 %] | "
        "mean [95 %] | held-out final policy: IQM; mean | vs thesis (IQM) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for g in _ordered(groups):
        best = g.heldout_successes("best")
        _, success = _thesis_cell(g.algorithm, g.scenario)
        seeds = " / ".join("—" if s.heldout is None else _pct(s.heldout["success_rate"])
                           for s in g.runs)  # fmt: skip
        if best:
            iqm_text, mean_text = _interval_text(best, stats.iqm), _interval_text(best, stats.mean)
            judged = "—" if success is None else _verdict_cell(stats.iqm(best), success)
        else:
            iqm_text = mean_text = judged = "— (no held-out test)"
        lines.append(
            f"| {g.scenario} | {g.title()} | {len(g.runs)} | {seeds} | {iqm_text} | "
            f"{mean_text} | {_final_aggregate(g)} | {judged} |"
        )
    return "\n".join(lines) + "\n" + _across_markdown(groups)


def _across_markdown(groups: Sequence[Group]) -> str:
    """Each algorithm over every scenario it has, and P(h-DDPG > baseline) per scenario
    both have, averaged; resampled within each scenario."""
    by_label: dict[str, dict[str, list[float]]] = {}
    for g in _ordered(groups):
        if scores := g.heldout_successes("best"):
            by_label.setdefault(g.title(), {})[g.scenario] = scores
    lines = []
    for label, tasks in by_label.items():
        if len(tasks) < 2:
            continue
        rng = np.random.default_rng(BOOTSTRAP_SEED)
        point, lo, hi = stats.aggregate_ci(list(tasks.values()), stats.iqm, rng, BOOTSTRAP_REPS)
        n = sum(len(v) for v in tasks.values())
        spread = (
            " (1 seed per scenario: no interval)"
            if n == len(tasks)
            else f" [{100 * lo:.0f}, {100 * hi:.0f}]"
        )
        lines.append(
            f"- {label}, {len(tasks)} scenarios, {n} seeds: IQM of held-out success "
            f"{_pct(point)}{spread}"
        )
    hddpg = [title for title in by_label if title.startswith(LABELS[PROPOSED])]
    for ours in hddpg:
        for other in (label for label in by_label if label not in hddpg):
            common = [sc for sc in by_label[ours] if sc in by_label[other]]
            if not common:
                continue
            x = [by_label[ours][sc] for sc in common]
            y = [by_label[other][sc] for sc in common]
            rng = np.random.default_rng(BOOTSTRAP_SEED)
            p, lo, hi = stats.probability_of_improvement_ci(x, y, rng, BOOTSTRAP_REPS)
            thin = [label for label, v in ((ours, x), (other, y)) if all(len(t) == 1 for t in v)]
            caveat = f" ({' and '.join(thin)}: 1 seed per scenario, spread unmeasured)" * bool(thin)
            lines.append(
                f"- P({ours} > {other}) on held-out success, over {len(common)} "
                f"scenario{'s' if len(common) > 1 else ''}: **{p:.2f}** [{lo:.2f}, {hi:.2f}]"
                f"{caveat}"
            )
    if not lines:
        return ""
    return "\nAcross scenarios (best policies held out):\n\n" + "\n".join(lines) + "\n"


def incompetent_markdown(runs: tuple[RunSummary, RunSummary]) -> str:
    """One line per run of the §5.7 comparison: best test, first ≥ 80 %, held out."""
    lines = [
        "\n§5.7, the incompetent actor (Fig 5.6/5.7), against the same seed without it:\n",
        "| run (seed) | actors | episodes reached; wall-clock | best 10-ep test | "
        "mean of the last 5 tests | first test ≥ 80 % | held-out, best policy | "
        "held-out, final policy | training success |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in runs:
        actors = len(s.basic[-1]["actor_reward_per_action"]) if s.basic else "?"
        lines.append(
            f"| {s.run} ({s.seed}) | {actors} | {_reached_cell(s)} | {_best_cell(s)} "
            f"| {last_tests_cell(s)} | {_first_cell(s)} "
            f"| {_heldout_cell(s)} | {final_cell(s)} | {_training_cell(s)} |"
        )
    return "\n".join(lines) + "\n"


# -- which runs ----------------------------------------------------------------------------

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


def groups_from_cells(results: Path, cells: Cells, cells_path: Path) -> list[Group]:
    """cells.toml's cells, each run checked to be the cell's algorithm and scenario."""
    groups = []
    for (algorithm, scenario), run_ids in cells.items():
        runs = [summarise(results / run) for run in run_ids]
        for s in runs:
            if (s.algorithm, s.scenario) != (algorithm, scenario):
                raise ConfigError(
                    f"{cells_path}: {s.run} is {s.algorithm} on {s.scenario}, "
                    f"listed as {(algorithm, scenario)}"
                )
        groups.append(Group(algorithm, scenario, runs))
    return groups


def _flat(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in table.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def groups_from_runs(folders: Sequence[Path], *, by_settings: bool = True) -> list[Group]:
    """Any runs grouped by algorithm, scenario and settings (config but ``[run]``); where
    one cell has several groups, each is named by the settings in which they differ.
    Settings are the config file's text, not the defaults a commit resolved them to: a
    run that set a default explicitly groups apart (``by_settings=False``: by algorithm
    and scenario only)."""
    runs = [summarise(f) for f in folders]
    for s in runs:
        if s.scenario not in SCENARIOS:
            raise ConfigError(f"report: {s.run} is {s.algorithm} on {s.scenario}, "
                              "not a compound scenario of Table 5-2")  # fmt: skip
    keyed: dict[tuple[str, str, str], list[RunSummary]] = {}
    for s in runs:
        key = json.dumps(_flat(s.settings) if by_settings else {}, sort_keys=True, default=str)
        keyed.setdefault((s.algorithm, s.scenario, key), []).append(s)
    groups = []
    for (algorithm, scenario, key), members in keyed.items():
        siblings = [json.loads(k) for (a, sc, k) in keyed if (a, sc) == (algorithm, scenario)]
        mine = json.loads(key)
        differ = sorted(
            k for k in set().union(*siblings) if len({json.dumps(s.get(k)) for s in siblings}) > 1
        )
        variant = ", ".join(f"{k}={json.dumps(mine.get(k))}" for k in differ if k in mine)
        if differ and not variant:
            variant = "defaults"
        groups.append(Group(algorithm, scenario, members, variant))
    return groups


def _resolve(results: Path, names: Sequence[str]) -> list[Path]:
    """Each ``--runs`` entry: a folder under RESULTS, or a path to a run folder."""
    out = []
    for name in names:
        under, path = results / name, Path(name)
        out.append(under if under.is_dir() else path)
    return out


# -- writing --------------------------------------------------------------------------------


def build(
    results: Path,
    cells_path: Path | None,
    out: Path,
    runs: Sequence[str] = (),
    *,
    by_settings: bool = True,
) -> list[Path]:
    """Write the table and every figure under ``out``; the paths written. ``runs``:
    report on those runs, grouped by configuration, instead of cells.toml's cells."""
    pair = None
    if runs:
        groups = groups_from_runs(_resolve(results, runs), by_settings=by_settings)
    else:
        if cells_path is None:
            raise ConfigError("report: give --runs or a cells.toml")
        cells, pair = read_cells(cells_path)
        groups = groups_from_cells(results, cells, cells_path)
    out.mkdir(parents=True, exist_ok=True)
    pictures = [
        f"- {s.run}: [{s.algorithm}, {s.scenario}, seed {s.seed}]"
        f"({os.path.relpath(s.folder / 'heldout-best.png', out)})"
        for g in _ordered(groups)
        for s in g.runs
        if (s.folder / "heldout-best.png").is_file()
    ]
    incompetent = (
        None if pair is None else (summarise(results / pair[0]), summarise(results / pair[1]))
    )
    source = ", ".join(runs) if runs else str(results)
    table = out / "TABLE_5_2.md"
    table.write_text(
        f"<!-- written by `hddpg report` from {source}; do not edit by hand -->\n\n"
        + table_markdown(groups, empty_cells=not runs)
        + aggregate_markdown(groups)
        + (incompetent_markdown(incompetent) if incompetent else "")
        + ("\nTrajectories of each run's best policy (held-out starts):\n\n" if pictures else "")
        + "".join(line + "\n" for line in pictures)
    )
    written = [table]
    img = out / "img"
    if incompetent is not None:
        written.append(
            report_figures.save(
                report_figures.incompetent_figure(incompetent), img / "report_incompetent.png"
            )
        )
    for scenario in SCENARIOS:
        members = [s for g in _ordered(groups) if g.scenario == scenario for s in g.runs]
        fig = report_figures.scenario_figure(scenario, members)
        if fig is not None:
            written.append(report_figures.save(fig, img / f"report_{scenario}.png"))
    profile = report_figures.profile_figure(_ordered(groups))
    if profile is not None:
        written.append(report_figures.save(profile, img / "report_profile.png"))
    return written


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="hddpg report", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "results", nargs="?", type=Path, default=None,
        help="the run folders' folder (default: docs/results, or runs with --runs)",
    )  # fmt: skip
    p.add_argument("--cells", type=Path, default=None, help="default: RESULTS/cells.toml")
    p.add_argument(
        "--runs", nargs="+", default=(), metavar="RUN",
        help="report on these runs (ids under RESULTS, or paths), grouped by configuration "
        "(default: the cells of cells.toml)",
    )  # fmt: skip
    p.add_argument(
        "--by", choices=("config", "cell"), default="config",
        help="--runs grouped by algorithm, scenario and config settings, or by cell only "
        "(default config)",
    )  # fmt: skip
    p.add_argument(
        "--out", type=Path, default=Path("report"),
        help="where TABLE_5_2.md and img/ go (default: report/; `--out docs` for the repo's)",
    )  # fmt: skip
    args = p.parse_args(argv)
    results = args.results or Path("runs" if args.runs else "docs/results")
    if not results.is_dir():
        raise ConfigError(f"report: {results} is not a folder")
    if args.runs and args.cells:
        raise ConfigError("report: --runs and --cells are two ways to choose runs; give one")
    cells = None if args.runs else (args.cells or results / "cells.toml")
    for path in build(results, cells, args.out, args.runs, by_settings=args.by == "config"):
        print(path)
    return 0
