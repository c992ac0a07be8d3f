"""Replay's n-step chains (``services.learner.chains``): the rewards of the next steps of
the *same* episode, the state after them, and nothing across episodes, simulators, lost
messages, overwritten positions or a checkpoint."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.recorder import ExperienceRecorder
from services.learner.replay import Replay


def frame_obs(k: int, newest: int, reset: bool = False) -> dict[str, np.ndarray]:
    """Frames that are constant images of their number (mod 251), as in test_replay."""
    ids = [newest] * k if reset else list(range(newest - k + 1, newest + 1))
    image = np.stack([np.full((64, 64), i % 251, np.uint8) for i in ids])
    return {"image": image, "sensors": np.full(6, float(newest), np.float32)}


class Episodes:
    """One simulator's synthetic episodes through a real ExperienceRecorder.

    Every transition's meta reward is the number of the frame it ends on (unique within
    the simulator), so a chain's rewards name the transitions it followed; ``truth`` maps
    that number to (steps left in the episode including this one, whether the episode
    ends terminated)."""

    def __init__(self, sim: str, offset: int, lengths: list[int], k: int = 4) -> None:
        self.rec = ExperienceRecorder(sim, frame_stack=k)
        self.k, self.offset = k, offset
        self.lengths = list(lengths)
        self.truth: dict[int, tuple[int, bool]] = {}
        self.frame = 0
        self.episode = 0
        self._begin()

    def _begin(self) -> None:
        self.rec.begin_episode(frame_obs(self.k, self.frame, reset=True))
        self.frame += 1
        self.left = self.lengths[self.episode % len(self.lengths)]
        self.ends_terminated = self.episode % 2 == 1

    def steps(self, n: int) -> None:
        for _ in range(n):
            obs = frame_obs(self.k, self.frame)
            obs["sensors"][:] = self.offset + self.frame
            end = self.left == 1
            self.rec.record(
                obs,
                action=np.zeros(2),
                actor=self.frame % 4,
                rewards=np.zeros(4, np.float32),
                meta_reward=float(self.offset + self.frame),
                terminated=end and self.ends_terminated,
                truncated=end and not self.ends_terminated,
            )
            self.truth[self.offset + self.frame] = (self.left, self.ends_terminated)
            self.frame += 1
            self.left -= 1
            if end:
                self.episode += 1
                self._begin()

    def take(self):
        return self.rec.take()


def check_chains(
    batch, truth: dict[int, tuple[int, bool]], n: int, *, complete: bool, newest=()
) -> None:
    """Every row's chain is the next steps of its own episode; ``complete``: as long as
    the episode allows (nothing lost or overwritten in between) but where it reaches one
    of the ``newest`` steps, whose successors have not arrived yet."""
    ns = batch.n_step
    assert ns is not None and ns.meta_rewards.shape == (len(batch), n)
    for i in range(len(batch)):
        first = int(batch.meta_reward[i])
        left, terminal = truth[first]
        steps = int(ns.steps[i])
        expected = min(n, left)
        if complete and first + steps - 1 not in newest:
            assert steps == expected, (first, steps, expected)
        assert 1 <= steps <= expected
        assert ns.meta_rewards[i, :steps].tolist() == [float(first + j) for j in range(steps)]
        assert not ns.meta_rewards[i, steps:].any()
        last = first + steps - 1
        assert ns.next_sensors[i, 0] == last  # s_t+n' is the state the last step ended in
        assert ns.next_image[i, -1, 0, 0] == (last % 10_000) % 251
        assert bool(ns.terminated[i]) == (terminal and steps == left)


def make(capacity: int = 2000, n_step: int = 3) -> Replay:
    return Replay(capacity, frame_stack=4, n_rewards=4, n_actors=4, n_step=n_step)


def interleaved(replay: Replay, sims: list[Episodes], rounds: int, batch: int) -> None:
    for _ in range(rounds):
        for sim in sims:
            sim.steps(batch)
            replay.add(sim.take())


@pytest.mark.parametrize("batch", [1, 3, 16])
def test_chains_follow_each_episode_across_batches_and_interleaved_simulators(batch):
    a = Episodes("a", 0, [5, 1, 8, 2, 13])
    b = Episodes("b", 10_000, [4, 7, 3])
    replay = make()
    interleaved(replay, [a, b], rounds=48 // batch, batch=batch)
    sample = replay.sample(512)
    # a batch ending mid-episode links to its source's next batch: no chain is short but
    # one that reaches a simulator's newest step
    check_chains(sample, a.truth | b.truth, 3, complete=True, newest={max(a.truth), max(b.truth)})
    assert (sample.n_step.steps == 3).sum() > 200


def test_no_chain_crosses_a_lost_message_or_an_overwritten_position():
    a = Episodes("a", 0, [30])
    replay = make(capacity=40)  # wraps: most positions are overwritten several times
    for k in range(40):
        a.steps(4)
        msg = a.take()
        if k != 20:  # one message lost
            replay.add(msg)
    assert replay.stats.lost_messages == 1
    sample = replay.sample(400)
    check_chains(sample, a.truth, 3, complete=True, newest={max(a.truth)})
    assert (sample.n_step.steps == 3).mean() > 0.8  # wrapping breaks no live chain


def test_a_chain_stops_where_its_episode_ends_and_says_whether_it_was_terminal():
    a = Episodes("a", 0, [2, 2, 1, 6])  # episodes of 2, 2 (terminal), 1, 6 (terminal) steps
    replay = make(n_step=5)
    a.steps(11)
    replay.add(a.take())
    a.steps(1)  # the first step of the next episode, so the 6-step one is whole
    replay.add(a.take())
    sample = replay.sample(300)
    check_chains(sample, a.truth, 5, complete=True, newest={max(a.truth)})
    assert set(sample.n_step.steps.tolist()) == {1, 2, 3, 4, 5}
    assert sample.n_step.terminated.any() and not sample.n_step.terminated.all()


def test_chains_survive_a_checkpoint():
    a = Episodes("a", 0, [9, 4])
    replay = make(capacity=500)
    a.steps(200)
    replay.add(a.take())
    restored = make(capacity=500)
    restored.load_state_arrays(replay.state_arrays())
    one = replay.sample(64, np.random.default_rng(5))
    two = restored.sample(64, np.random.default_rng(5))
    assert np.array_equal(one.meta_reward, two.meta_reward)
    for name in ("meta_rewards", "steps", "terminated", "next_image", "next_sensors"):
        assert np.array_equal(getattr(one.n_step, name), getattr(two.n_step, name)), name
    check_chains(two, a.truth, 3, complete=True, newest={max(a.truth)})


def test_a_replay_without_n_step_hands_no_chains():
    a = Episodes("a", 0, [5])
    replay = make(n_step=1)
    a.steps(20)
    replay.add(a.take())
    assert replay.sample(8).n_step is None
    with pytest.raises(ValueError, match="n_step"):
        make(n_step=0)
