"""The simulator's act–step–record loop without Zenoh (services/sim/loop.py): the real
env and policy of the smoke experiment (h-DDPG, ApproachObject, image-free, 10-step
episodes, batches of 8) with in-memory seams. It sends exactly what its sink allows and
keeps what the sink does not accept, records the version of the weights it acts on,
applies exploration only when an episode begins, and counts what a simulator reports."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator

import numpy as np
import pytest

from agents.common.weights import export_weights
from agents.core import Exploration
from agents.registry import algorithm
from hddpg.errors import HddpgError
from protocol.messages import ExperienceBatch
from protocol.recorder import ExperienceRecorder
from services.config import Experiment
from services.sim.loop import (
    ActingLoop,
    Control,
    MemorySink,
    MemoryWeights,
    ScheduledControl,
    Step,
    first_episode_seeded,
)
from services.sim.registry import make_env


class BudgetSink:
    """An in-memory sink with a budget of transitions, as a simulator's credit is one."""

    def __init__(self, budget: int, *, accepting: bool = True) -> None:
        self.budget, self.open = budget, accepting
        self.batches: list[ExperienceBatch] = []
        self.waits = 0

    @property
    def sent(self) -> int:
        return sum(len(b) for b in self.batches)

    def may_step(self, pending: int) -> bool:
        return self.budget - self.sent > pending

    def wait(self, pending: int) -> None:
        self.waits += 1

    def accepting(self) -> bool:
        return self.open

    def send(self, batch: ExperienceBatch) -> None:
        self.batches.append(batch)


@pytest.fixture
def parts(smoke: Experiment) -> Iterator[tuple]:
    env = make_env(smoke.env.scenario, smoke.env.config)
    policy = algorithm(smoke.agent.algorithm).policy_cls(
        smoke.agent.config, smoke.spec.obs_spec, device="cpu"
    )
    policy.seed(3)
    recorder = ExperienceRecorder("loop-test", frame_stack=smoke.spec.wire_frame_stack)
    yield env, policy, recorder
    env.close()


def make_loop(parts, sink, *, weights=None, control=None, reset_seed=None) -> ActingLoop:
    env, policy, recorder = parts
    return ActingLoop(
        env,
        policy,
        recorder,
        weights=weights or MemoryWeights(),
        sink=sink,
        control=control or ScheduledControl(),
        reset_seed=reset_seed or first_episode_seeded(11),
        batch_size=8,
    )


def test_the_loop_sends_exactly_what_its_sink_allows_in_batches_and_at_episode_ends(parts):
    sink = BudgetSink(budget=25)
    weights = MemoryWeights()
    weights.offer(export_weights(parts[1].network))
    loop = make_loop(parts, sink, weights=weights)
    loop.run(stop=lambda: sink.waits > 0)  # until it must wait for more room

    assert loop.steps == 25 == sink.sent == loop.transitions_sent
    assert loop.batches == len(sink.batches) and parts[2].pending == 0
    assert [b.seq for b in sink.batches] == list(range(len(sink.batches)))
    for b in sink.batches:  # each goes at its episode's end, or when 8 are held
        ended = np.logical_or(b.terminated, b.truncated)
        assert not ended[:-1].any(), b.step
        assert b is sink.batches[-1] or ended[-1] or len(b) == 8, (len(b), b.step)
    assert all(len(b) <= 8 for b in sink.batches)
    assert all((b.weights_version == 1).all() for b in sink.batches)  # the offered weights
    ends = sum(int(np.logical_or(b.terminated, b.truncated).sum()) for b in sink.batches)
    assert ends == loop.episodes >= 2  # 10-step episodes


def test_what_the_sink_does_not_accept_is_held_within_its_allowance_then_sent(parts):
    sink = BudgetSink(budget=12, accepting=False)
    loop = make_loop(parts, sink)
    loop.run(stop=lambda: sink.waits > 0)
    assert loop.steps == 12 and parts[2].pending == 12 and not sink.batches
    sink.open, sink.waits = True, 0
    loop.run(stop=lambda: sink.waits > 0)
    assert loop.steps == 12 and sink.sent == 12 and parts[2].pending == 0  # all of it, once


def test_exploration_is_applied_when_an_episode_begins_never_inside_one(parts):
    def schedule(env_steps: int) -> Exploration:
        return Exploration(sigma=(0.01 * (1 + env_steps % 7),), epsilon=1.0 / (1 + env_steps))

    policy = parts[1]
    seen: list[tuple[int, float, float, int]] = []
    loop = make_loop(parts, MemorySink(lambda b: None), control=ScheduledControl(schedule))

    def watch(step: Step) -> None:
        episode = loop.episodes - int(step.done)  # the episode this step belongs to
        seen.append((episode, policy.epsilon, float(policy.sigma[0]), loop.steps))

    loop.run(stop=lambda: loop.episodes >= 4, after_step=watch)
    starts = {}
    for episode, epsilon, sigma, steps in seen:
        starts.setdefault(episode, (epsilon, sigma, steps - 1))  # steps before its first
        assert (epsilon, sigma) == starts[episode][:2]  # constant within an episode
    for epsilon, sigma, steps_before in starts.values():
        expected = schedule(steps_before)
        assert epsilon == expected.epsilon and sigma == pytest.approx(expected.sigma[0])
    assert loop.exploration == Control((0.01 * (1 + starts[3][2] % 7),), 1 / (1 + starts[3][2]))


class OneBadControl:
    """σ for 3 actors (the policy has 4) at the second episode, a good one at the third."""

    def __init__(self) -> None:
        self.taken = 0
        self.refusals: list[tuple[Control, HddpgError]] = []

    def take(self, env_steps: int) -> Control | None:
        self.taken += 1
        return {
            1: Control((0.2,), 0.5, version=1),
            2: Control((0.1, 0.1, 0.1), 0.0, version=2),
            3: Control((0.3,), 0.25, version=3),
        }.get(self.taken)

    def refused(self, control: Control, error: HddpgError) -> None:
        self.refusals.append((control, error))


def test_a_control_the_policy_refuses_is_reported_and_the_last_one_stays(parts):
    policy, control = parts[1], OneBadControl()
    loop = make_loop(parts, MemorySink(lambda b: None), control=control)
    loop.run(stop=lambda: loop.episodes >= 2)
    assert [c.version for c, _ in control.refusals] == [2]
    assert loop.exploration is not None and loop.exploration.version == 1
    assert policy.epsilon == 0.5 and np.allclose(policy.sigma, 0.2)
    loop.run(stop=lambda: loop.episodes >= 3)
    assert loop.exploration.version == 3 and policy.epsilon == 0.25


def test_the_loop_counts_steps_episodes_events_and_returns_and_seeds_its_resets(parts):
    steps: list[Step] = []
    seeds: list[int] = []
    first = first_episode_seeded(11)

    def reset_seed(episode: int) -> int | None:
        seeds.append(episode)
        return first(episode)

    loop = make_loop(parts, MemorySink(lambda b: None), reset_seed=reset_seed)
    loop.run(stop=lambda: loop.episodes >= 5, after_step=steps.append)

    assert loop.steps == len(steps) and loop.episodes == sum(s.done for s in steps) == 5
    assert loop.events == Counter(s.info["event"] for s in steps if s.info["event"] is not None)
    returns, total = [], 0.0
    for s in steps:
        total += s.reward
        assert s.episode_return == pytest.approx(total)
        if s.done:
            returns.append(total)
            total = 0.0
    assert list(loop.returns) == pytest.approx(returns)
    assert loop.return_mean() == pytest.approx(np.mean(returns))
    assert seeds == [0, 1, 2, 3, 4]  # one reset per episode, numbered from 0
    assert first(0) == 11 and first(1) is None


def test_new_weights_are_loaded_between_steps_and_recorded_with_what_they_chose(parts):
    policy = parts[1]
    batches: list[ExperienceBatch] = []
    weights = MemoryWeights()
    loop = make_loop(parts, MemorySink(batches.append), weights=weights)
    halved = {k: a * 0.5 for k, a in export_weights(policy.network).items()}
    expected = {k: a.copy() for k, a in halved.items()}
    for _ in range(5):
        loop.step()
    weights.offer(halved)
    for array in halved.values():
        np.add(array, 100.0, out=array)  # the offer was a copy
    for _ in range(5):
        loop.step()
    loop.send()

    versions = np.concatenate([b.weights_version for b in batches])
    assert versions.tolist() == [0] * 5 + [1] * 5
    loaded = export_weights(policy.network)
    assert all(np.array_equal(loaded[k], expected[k]) for k in expected)
