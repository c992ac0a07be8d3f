"""``hddpg eval RUN``: the held-out test of a saved policy.

The evaluator's periodic tests are 10 episodes each and pick the best of ~50 of them, so
"best 10-episode success" is an optimistic figure (the thesis's Table 5-2 reports it).
This command tests one saved policy on many episodes (100 by default) from start poses
no periodic test used (seeds ``derive_seed(run seed, "heldout", j)``), without
exploration, and reports what a reviewer needs to trust it:

- success rate with its Wilson 95 % interval,
- mean episode reward ± std, mean steps,
- events by kind (success / crash / tipped / stuck / time_limit);
- on a Gymnasium env of the user's own (``[env] gym_id``), which has no success flag:
  the mean episode return ± std and its standard error instead of
  the success figures, and no trajectory pictures (there is no arena to draw);
- which actor acted at what share of the steps (h-DDPG's meta choice, DQN's fixed
  skill) and how often the choice changed from one step to the next (``choice_figures``);
- for h-DDPG, what each skill does alone: its mean action and the speed and yaw rate it
  drives (``skill_motions``);

as JSON (``runs/<run>/heldout-<which>.json``, or ``--out``, with the ``provenance`` of the
code that ran the test: commit, versions, machine, the run's config hash and seed; the
policy's own, from training, is under ``policy``) and a picture of the first
``--pictures`` trajectories (``.png`` beside it).

``--starts confirmation`` draws the starts from another seed namespace
(``derive_seed(run seed, "confirmation", j)``), disjoint from the development set's and
from every test's, and writes ``heldout-<which>-confirmation.json``: the set an A/B
study's winner is confirmed on after its arms were chosen on the development set.

``--checkpoint best`` is the policy of the run's best periodic test, ``latest`` that of
its latest test (both kept by the evaluator in ``runs/<run>/policies/``), ``final`` the
acting weights of the learner's newest checkpoint (written when it stops: the policy
training ended with, what ``hddpg report`` calls the final policy), and an integer N
those of ``ckpt-N.pt``.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hddpg.errors import ConfigError
from hddpg.machine import describe_machine
from hddpg.provenance import provenance
from hddpg.stats import wilson_interval
from services.evaluator.testing import Episode, choice_figures, value_figures
from tools.saved import open_run, policy_and_env, saved_weights

STARTS = {"development": "heldout", "confirmation": "confirmation"}
"""The held-out start sets by name: the seed word of each one's start poses."""


def run_heldout(
    exp: Any,
    weights: dict[str, np.ndarray],
    episodes: int,
    *,
    seed_word: str = "heldout",
    keep_poses: int = 0,
    progress: Any = None,
) -> dict[str, Any]:
    """``episodes`` noise-free compound episodes, run as the evaluator runs its tests
    (``testing.run_episode``); the figures, and the poses of the first ``keep_poses``."""
    from services.evaluator.testing import run_episode
    from services.runtime import derive_seed

    policy, env = policy_and_env(exp, weights)
    if exp.test_return:
        keep_poses = 0  # a user's env has no pose to draw
    trajectories: list[dict[str, Any]] = []
    run: list[Episode] = []
    try:
        for j in range(episodes):
            poses: list[np.ndarray] | None = [] if j < keep_poses else None
            seed = derive_seed(exp.run.seed, seed_word, j)
            ep = run_episode(env, policy, seed=seed, poses=poses, to_env=exp.spec.action.to_env)
            run.append(ep)
            if poses is not None:
                trajectories.append({"poses": np.asarray(poses), "event": ep.event})
            if progress is not None:
                progress(j + 1, sum(e.success for e in run))
    finally:
        env.close()
    figures = heldout_figures(
        run,
        by_return=exp.test_return,
        success_reward=exp.env.config.meta_reward,
        gamma=exp.agent.spec.chooser_gamma(exp.agent.config),
        choices=policy.n_actors > 1,  # DDPG has one actor: no choice to report
    )
    return {**figures, "_trajectories": trajectories}


def heldout_figures(
    run: Sequence[Episode],
    *,
    by_return: bool = False,
    success_reward: float | None = None,
    gamma: float | None = None,
    choices: bool = True,
) -> dict[str, Any]:
    """What a held-out JSON says of ``run``'s episodes: success with its Wilson interval
    (or, ``by_return``, the mean return and its standard error), reward, steps, events,
    and where a chooser picked actors its choice and value figures (``peers/`` too)."""
    episodes = len(run)
    rewards = [e.reward for e in run]
    events = Counter(str(e.event) for e in run)
    successes = events["success"]
    lo, hi = wilson_interval(successes, episodes)
    scored = (
        {"return_mean": float(np.mean(rewards)),
         "return_sem": float(np.std(rewards, ddof=1) / np.sqrt(episodes)) if episodes > 1 else 0.0}
        if by_return
        else {"success_rate": successes / episodes, "success_wilson95": [lo, hi]}
    )  # fmt: skip
    return {
        "episodes": episodes,
        **scored,
        "reward_mean": float(np.mean(rewards)),
        "reward_std": float(np.std(rewards)),
        "steps_mean": float(np.mean([e.steps for e in run])),
        "events": dict(sorted(events.items())),
        **(choice_figures([e.actors for e in run]) if choices else {}),
        **value_figures(run, success_reward, gamma),
    }


def skill_motions(
    exp: Any, weights: dict[str, np.ndarray], *, episodes: int = 3, steps: int = 8
) -> dict[str, dict[str, Any]]:
    """What each actor does when forced to act alone, without noise: its mean action
    (thesis units) and the motion it produces (speed m/s, yaw rate °/s) — a skill that
    saturates at ±5 units shows here (1.1 m/s, ~245 °/s)."""
    from scenarios import tasks
    from services.runtime import derive_seed
    from services.sim.physics import CONTROL_PERIOD_S
    from services.sim.robot import Pose2D
    from services.sim.units import thesis_to_env

    policy, env = policy_and_env(exp, weights)
    out = {}
    try:
        for g, name in enumerate(env.unwrapped.task_names[: policy.n_actors]):
            actions, motions = [], []
            for j in range(episodes):
                obs, info = env.reset(seed=derive_seed(exp.run.seed, "skills", j))
                policy.begin_episode()
                for _ in range(steps):
                    before = Pose2D(*info["pose"])
                    d = policy.act(obs, explore=False, actor=g)
                    obs, _, terminated, truncated, info = env.step(thesis_to_env(d.action))
                    actions.append(d.action)
                    m = tasks.measure_motion(before, Pose2D(*info["pose"]), CONTROL_PERIOD_S)
                    motions.append((m.speed_mps, m.yaw_rate_dps))
                    if terminated or truncated:
                        break
            a, m = np.mean(actions, axis=0), np.mean(motions, axis=0)
            out[name] = {
                "action_mean": [round(float(x), 3) for x in a],
                "speed_mps": round(float(m[0]), 3),
                "yaw_rate_dps": round(float(m[1]), 1),
            }
    finally:
        env.close()
    return out


def trajectories_figure(
    exp: Any, trajectories: list[dict[str, Any]], title: str, path: Path
) -> None:
    """The arena from above with the held-out episodes' trajectories (Fig 5.2, right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from services.sim.registry import make_env
    from tools.show import draw_layout, draw_trajectory

    env = make_env(exp.env.scenario, exp.env.config)
    try:
        layout = env.unwrapped.layout
    finally:
        env.close()
    fig, ax = plt.subplots(figsize=(6, 6), constrained_layout=True)
    draw_layout(ax, layout)
    for t in trajectories:
        draw_trajectory(ax, t["poses"], t["event"])
    ax.set_title(title, fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hddpg eval",
        description="Held-out test of a run's saved policy (success with a Wilson 95 % interval).",
    )
    p.add_argument("run", help="run id (a folder under --runs-dir)")
    p.add_argument(
        "--checkpoint",
        default="best",
        help="best | latest (the tested policies) | final (the newest learner checkpoint) | N "
        "(ckpt-N.pt); default best",
    )
    p.add_argument("--episodes", type=int, default=100, help="test episodes (default 100)")
    p.add_argument(
        "--starts",
        choices=sorted(STARTS),
        default="development",
        help="the held-out start set (default development; confirmation: a separate seed "
        "namespace, for confirming an A/B study's winner)",
    )
    p.add_argument("--runs-dir", type=Path, default=Path("runs"), help="default runs")
    p.add_argument(
        "--pictures", type=int, default=10, help="trajectories drawn (default 10; 0: none)"
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="JSON file (default RUN/heldout-CHECKPOINT.json, -confirmation before .json "
        "for the confirmation starts)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    from rich.progress import Progress

    args = _parser().parse_args(argv)
    if args.episodes < 1:
        raise ConfigError(f"--episodes: expected a positive integer, got {args.episodes}")
    folder, exp = open_run(args.runs_dir, args.run, "eval")
    if not (exp.test_compound or exp.test_return):
        raise ConfigError(f"run {args.run!r}: {exp.env.scenario} has no compound task to test")
    which = str(args.checkpoint)
    weights, info = saved_weights(folder, exp, which)
    t0 = time.monotonic()
    with Progress(transient=True) as bar:
        task = bar.add_task(f"{args.run} ({which})", total=args.episodes)

        def progress(done: int, successes: int) -> None:
            bar.update(task, completed=done, description=f"{args.run} ({which}) {successes}/{done}")

        word = STARTS[args.starts]
        res = run_heldout(
            exp, weights, args.episodes, seed_word=word, keep_poses=args.pictures,
            progress=progress,
        )  # fmt: skip
    trajectories = res.pop("_trajectories")
    if exp.test_basic:  # actors of basic skills under a compound choice (h-DDPG)
        res["skills"] = skill_motions(exp, weights)
    out = args.out or folder.heldout_file(which, args.starts)
    report = {
        "run": args.run,
        "checkpoint": which,
        "policy": info,
        "scenario": exp.env.scenario,
        "algorithm": exp.agent.algorithm,
        **res,
        "starts": args.starts,
        "seeds": f"derive_seed({exp.run.seed}, '{word}', j), j = 0..{args.episodes - 1}",
        "wall_s": round(time.monotonic() - t0, 1),
        "machine": describe_machine(),
        "provenance": provenance(exp.source, exp.run.seed),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1) + "\n")
    at = info.get("global_episode", info.get("checkpoint", "?"))
    if exp.test_return:
        print(
            f"{args.run} ({which}, {at}): return {res['return_mean']:.1f} ± "
            f"{res['reward_std']:.1f} (standard error {res['return_sem']:.1f}) over "
            f"{args.episodes} episodes, steps {res['steps_mean']:.1f}"
        )
    else:
        lo, hi = res["success_wilson95"]
        print(
            f"{args.run} ({which}, {at}): success {res['success_rate']:.0%} (Wilson 95 % "
            f"{lo:.0%}–{hi:.0%}) over {args.episodes} episodes, reward {res['reward_mean']:.2f} "
            f"± {res['reward_std']:.2f}, steps {res['steps_mean']:.1f}, events {res['events']}"
        )
    shares = res.get("choices", {})
    for g, (name, sk) in enumerate(res.get("skills", {}).items()):
        print(
            f"  skill {name}: action {sk['action_mean']}, {sk['speed_mps']:.2f} m/s, "
            f"{sk['yaw_rate_dps']:.1f} °/s; chosen at {shares.get(str(g), 0.0):.0%} of steps"
        )
    if shares:
        print(f"  choices (share of steps): {shares}; changed at {res['switch_rate']:.0%} of steps")
    if "action_gap_mean" in res:
        print(
            f"  meta values: action gap {res['action_gap_mean']:.3f} (median "
            f"{res['action_gap_median']:.3f}), greedy Q {res['q_max_mean']:.2f}"
        )
    if "start_q_mean" in res:
        print(
            f"  at the start: Q of the choice {res['start_q_mean']:.2f}, discounted return "
            f"earned {res['start_return_mean']:.2f} "
            f"(Q − return {res['start_q_minus_return_mean']:+.2f})"
        )
    print(f"wrote {out}")
    if trajectories:
        png = out.with_suffix(".png")
        title = (
            f"{exp.agent.algorithm} {exp.env.scenario}, run {args.run} ({which}): "
            f"{len(trajectories)} held-out episodes"
        )
        trajectories_figure(exp, trajectories, title, png)
        print(f"wrote {png}")
    return 0
