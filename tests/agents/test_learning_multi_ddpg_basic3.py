"""multi-DDPG learns the three basic tasks of §3.6 at once (image-free Basic3 env).

Within the budget every actor reaches >= 0.8 average reward per action on its own task.
The straight actor learns to drive straight at full speed ([5, 5], 0.55 m per step) until
the wall; it does not learn to slow down (eq 4.2 bootstraps every head with one target
actor chosen in turn, so 2/3 of the straight head's targets continue with a turning
actor: its Q is mostly the immediate reward). How far it gets before the crash is the
arena's size: 0.75 per action in a 6 m arena, 0.87 in the 12 m one read off the thesis's
Fig 3.4 (services/sim/world.py). See agents/README.md ("Learning tests").

Table 4-1's hyper-parameters (critic lr 1e-3, γ 0.9, actors lr 1e-4, l2 0.01, M 64,
OU σ 0.12, φ 0.001, S_max 100, crash punishment −0.5) on the image-free variant
(sensors only: four ranges and two wheel speeds), one update per environment step after
500 steps, actors taking turns one episode each, every step scored by all three tasks.
OU σ 0.12 is read in normalised units here (``noise_units="normalized"``, 0.6 thesis
units): seeds 0-4 then all pass at the first test (~1 000 steps, [0.87, 1, 1]); with
the default thesis-unit σ seeds 0-2 pass at 1 003, 1 005 and 3 028 steps.
Tests: each actor drives two 40-step episodes without noise from fixed random poses.

What the learned actors do is a fixed action each (full speed straight, spin left, spin
right), so meeting the thresholds alone would not show learning: the right fixed
actions, hard-wired, meet them too. Here the actors are paid for the tasks in a shuffled
order (actor 0 for "right", 1 for "straight", 2 for "left"), which only the rewards tell;
the test runs the tasks' own fixed actions in the usual order and the untrained actors as
baselines that must fail it, and holds each learned actor to the best fixed action for
its task (the slow ideal [1.18, 1.18] scores more than full speed on "straight").
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from agent_loops import Replay, Step, run_episode

from agents.common.acting import Decision
from agents.common.spec import ObsSpec
from agents.multi_ddpg.acting import MultiDDPGPolicy
from agents.multi_ddpg.config import MultiDDPGConfig
from agents.multi_ddpg.learning import MultiDDPGLearner
from scenarios.tasks import TASKS

BUDGET_STEPS = 4000
THRESHOLD = 0.8
SPEC = ObsSpec(frame_stack=3, image=False)
TASK_OF_ACTOR = np.array([2, 0, 1])  # Basic3's (straight, left, right): actor g paid for task
IDEAL = {name: TASKS[name].ideal_action for name in ("straight", "left", "right")}
FIXED_ACTIONS = [  # one fixed action per task, ideal and at full speed, in Basic3's order
    (IDEAL["straight"], (5.0, 5.0)),
    (IDEAL["left"], (-5.0, 5.0)),
    (IDEAL["right"], (5.0, -5.0)),
]


class FixedActions:
    """A policy whose actor g always does ``actions[g]`` (thesis units)."""

    def __init__(self, actions) -> None:
        self.actions = [np.asarray(a, np.float32) for a in actions]

    def begin_episode(self) -> None:
        pass

    def act(self, obs, *, explore, actor=None):
        return Decision(self.actions[actor].copy(), actor)


def basic3_config(seed: int, **overrides) -> MultiDDPGConfig:
    settings = {"n_actors": 3, "noise_units": "normalized", "seed": seed} | overrides
    return MultiDDPGConfig(**settings)


def paid(info, task_of_actor=TASK_OF_ACTOR) -> np.ndarray:
    """The reward vector in the actors' order: element g is actor g's task."""
    return info["rewards"][np.asarray(task_of_actor)]


def actor_scores(
    policy, test_env, n_actors: int = 3, episodes: int = 2, task_of_actor=TASK_OF_ACTOR
) -> np.ndarray:
    """Average reward per action of each actor on its own task, without noise."""
    from services.sim.units import thesis_to_env

    scores = []
    for g in range(n_actors):
        rewards = []
        for e in range(episodes):
            ep = run_episode(
                test_env,
                policy,
                explore=False,
                actor=g,
                to_env=thesis_to_env,
                wrap_obs=lambda o: o,
                reward_vector=lambda r, info: paid(info, task_of_actor),
                seed=10_000 + e,
            )
            rewards.extend(ep.rewards[:, g])
        scores.append(float(np.mean(rewards)))
    return np.array(scores)


def best_fixed_score(task: int, test_env) -> float:
    """The best score of the fixed actions for ``task`` on the test's episodes."""
    return max(
        actor_scores(FixedActions([a] * 3), test_env, 1, task_of_actor=[task])[0]
        for a in FIXED_ACTIONS[task]
    )


def train_basic3(
    seed: int, budget: int = BUDGET_STEPS, eval_every: int = 1000, **overrides
) -> tuple[int | None, np.ndarray, dict[str, np.ndarray]]:
    """Steps to the threshold (None: not within ``budget``), the last scores, baselines."""
    from services.sim import EnvConfig, make_env
    from services.sim.units import thesis_to_env

    torch.manual_seed(seed)
    config = basic3_config(seed, **overrides)
    learner = MultiDDPGLearner(config, SPEC, device="cpu")
    policy = MultiDDPGPolicy(config, SPEC)
    policy.seed(seed)
    env = make_env("Basic3", EnvConfig(image=False, seed=seed))
    test_env = make_env("Basic3", EnvConfig(image=False, max_steps=40, seed=seed + 1))
    with torch.random.fork_rng():  # the baselines leave the training's randomness alone
        untrained = MultiDDPGPolicy(config, SPEC)
        untrained.load_weights(learner.export_weights())
    baselines = {
        "untrained": actor_scores(untrained, test_env),
        "fixed, usual order": actor_scores(FixedActions(a for a, _ in FIXED_ACTIONS), test_env),
        "best fixed action": np.array([best_fixed_score(t, test_env) for t in TASK_OF_ACTOR]),
    }
    replay = Replay(budget, SPEC, 3, 2)
    rng = np.random.default_rng(seed)
    steps, scores = 0, np.zeros(3)

    def learn(step: Step) -> None:
        nonlocal steps
        replay.add(step)
        steps += 1
        if replay.size >= 500:
            learner.update(replay.sample(config.batch_size, rng))
            policy.load_weights(learner.export_weights())

    episode, next_eval = 0, eval_every
    while steps < budget:
        run_episode(
            env,
            policy,
            explore=True,
            actor=None,
            to_env=thesis_to_env,
            wrap_obs=lambda o: o,
            reward_vector=lambda r, info: paid(info),
            seed=seed * 100_000 + episode,
            on_step=learn,
        )
        episode += 1
        if steps >= next_eval:
            next_eval += eval_every
            scores = actor_scores(policy, test_env)
            print(f"{steps} steps: reward per action {scores.round(3)}")  # shown on a failure
            if np.all(scores >= THRESHOLD):
                return steps, scores, baselines
    return None, scores, baselines


@pytest.mark.slow
@pytest.mark.timeout(900)  # a failing run trains the whole budget: > 300 s on a loaded CI box
def test_multi_ddpg_learns_the_three_basic_tasks_within_the_budget():
    steps, scores, baselines = train_basic3(seed=1)
    report = f"learned {scores} after {steps or BUDGET_STEPS} steps; baselines {baselines}"
    # neither the untrained actors nor the tasks' fixed actions in the usual order pass
    assert np.all(baselines["untrained"] < 0.2), report
    assert np.all(baselines["fixed, usual order"] < 0.2), report
    assert steps is not None, report
    # each actor found its own task from the rewards alone, near the best fixed action (the
    # straight actor at full speed meets the wall: 0.87 against the slow ideal's 1.0)
    assert np.all(scores >= baselines["best fixed action"] - 0.2), report
