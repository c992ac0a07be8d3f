"""Frames sent once, transitions rebuilt exactly: recorder -> bytes -> reassembler.

A small stand-in camera produces observations exactly as CONTRACTS.md describes them
(k stacked frames, oldest first, all k equal to the first frame after a reset); the
reassembled (s_t, s_t+1) images must equal the observations the simulator saw.
"""

from collections import deque

import numpy as np
import pytest

from protocol.codec import decode, encode
from protocol.errors import ProtocolError
from protocol.messages import ExperienceBatch
from protocol.reassembly import FrameStore, Reassembler
from protocol.recorder import ExperienceRecorder


class StackingCamera:
    """Observations like the env's: a deque of the k newest distinct random frames."""

    def __init__(self, k, seed=0, shape=(64, 64)):
        self.k, self.rng, self.shape = k, np.random.default_rng(seed), shape
        self.frames: deque = deque(maxlen=k)

    def _frame(self):
        return self.rng.integers(0, 256, self.shape, dtype=np.uint8)

    def reset(self):
        first = self._frame()
        self.frames.extend([first] * self.k)
        return self.obs()

    def step(self):
        self.frames.append(self._frame())
        return self.obs()

    def obs(self):
        return {
            "image": np.stack(self.frames) if self.k else None,
            "sensors": self.rng.random(6).astype(np.float32),
        }


def run_episodes(rec, camera, lengths, batch_every, on_batch):
    """Play episodes; return the (obs, next_obs) of every transition in order."""
    seen = []
    for length in lengths:
        obs = camera.reset()
        rec.begin_episode({k: v for k, v in obs.items() if v is not None})
        for t in range(length):
            nxt = camera.step()
            last = t == length - 1
            rec.record(
                {k: v for k, v in nxt.items() if v is not None},
                action=[1.18, -1.18], actor=t % 3, rewards=[1.0, 0.0, 0.5], meta_reward=-0.01,
                terminated=last and length % 2 == 0, truncated=last and length % 2 == 1,
                event=("crash" if length % 2 == 0 else "time_limit") if last else None,
                weights_version=7,
            )  # fmt: skip
            seen.append((obs, nxt))
            obs = nxt
            if rec.pending >= batch_every or last:
                on_batch(decode(ExperienceBatch, encode(rec.take())))
    return seen


@pytest.mark.parametrize("k", [1, 3, 4])
def test_reassembled_stacks_equal_the_observations_the_simulator_saw(k):
    rec, camera, reasm = ExperienceRecorder("sim-0", k), StackingCamera(k), Reassembler(1000)
    out = []
    seen = run_episodes(rec, camera, [5, 1, 8, 2], 3, lambda b: out.append(reasm.ingest(b)))
    image = np.concatenate([t.image for t in out])
    next_image = np.concatenate([t.next_image for t in out])
    assert image.shape == (len(seen), k, 64, 64)
    for i, (obs, nxt) in enumerate(seen):
        assert np.array_equal(image[i], obs["image"]), i
        assert np.array_equal(next_image[i], nxt["image"]), i
    step = np.concatenate([t.step for t in out])
    episode = np.concatenate([t.episode for t in out])
    assert step.tolist() == [*range(5), 0, *range(8), 0, 1]
    assert episode.tolist() == [0] * 5 + [1] + [2] * 8 + [3] * 2
    ends = np.concatenate([t.terminated | t.truncated for t in out])
    assert np.flatnonzero(ends).tolist() == [4, 5, 13, 15]
    assert reasm.stats.lost_messages == 0 and reasm.stats.missing_frame_transitions == 0


def test_each_frame_crosses_the_wire_once():
    rec, camera = ExperienceRecorder("sim-0", 4), StackingCamera(4)
    batches = []
    seen = run_episodes(rec, camera, [10, 10], 4, batches.append)
    ids = np.concatenate([b.frame_ids for b in batches])
    assert ids.tolist() == list(range(len(seen) + 2))  # one per step + one per reset


def test_reset_stack_repeats_the_reset_frame_and_then_shifts():
    rec, camera = ExperienceRecorder("sim-0", 3), StackingCamera(3)
    batches = []
    run_episodes(rec, camera, [3], 10, batches.append)
    (b,) = batches
    assert b.stack.tolist() == [[0, 0, 0], [0, 0, 1], [0, 1, 2]]
    assert b.next_stack.tolist() == [[0, 0, 1], [0, 1, 2], [1, 2, 3]]


def test_image_free_batches_have_empty_stacks_and_no_frames():
    rec, camera, reasm = ExperienceRecorder("sim-0", 0), StackingCamera(0), Reassembler(10)
    out = []
    run_episodes(rec, camera, [4], 2, lambda b: out.append(reasm.ingest(b)))
    assert all(t.image is None and t.next_image is None for t in out)
    assert sum(len(t) for t in out) == 4


def test_lost_and_duplicated_batches_are_counted_and_duplicates_dropped():
    rec, camera, reasm = ExperienceRecorder("sim-0", 2), StackingCamera(2), Reassembler(100)
    batches = []
    run_episodes(rec, camera, [12], 2, batches.append)
    for b in batches[:2]:
        reasm.ingest(b)
    assert len(reasm.ingest(batches[1])) == 0  # a repeat
    reasm.ingest(batches[4])  # seq 2 and 3 lost
    assert reasm.stats.duplicate_messages == 1 and reasm.stats.lost_messages == 2
    # frames sent in the lost batches are missing: those transitions are dropped, counted
    assert reasm.stats.missing_frame_transitions >= 1


def test_the_frame_store_is_bounded_and_forgets_the_oldest_first():
    store = FrameStore(capacity=5)
    frames = np.arange(8 * 4, dtype=np.uint8).reshape(8, 2, 2)
    store.put("s", np.arange(8), frames)
    assert len(store) == 5 and store.pixels.shape == (5, 2, 2)
    slots = store.slots("s", np.arange(8))
    assert (slots[:3] == -1).all() and (slots[3:] >= 0).all()
    assert np.array_equal(store.gather(slots[3:]), frames[3:])
    store.put("t", [0], frames[:1])  # another source's id 0 is a different frame
    assert store.slots("s", [3])[0] == -1 and store.slots("t", [0])[0] >= 0


def held_fraction(capacity, k=4, sims=3, n_keep=40):
    """Play interleaved sims; the fraction of the newest n_keep transitions still rebuildable."""
    reasm = Reassembler(frame_capacity=capacity)
    recs = [ExperienceRecorder(f"sim-{i}", k) for i in range(sims)]
    cams = [StackingCamera(k, seed=i, shape=(8, 8)) for i in range(sims)]
    batches = []
    for rec, cam in zip(recs, cams, strict=True):
        rec.begin_episode(cam.reset())
    for t in range(60):  # short episodes (many reset frames), one transition per batch
        for i, (rec, cam) in enumerate(zip(recs, cams, strict=True)):
            end = (t * 7 + i) % 3 == 0
            rec.record(cam.step(), action=[0, 0], actor=0, rewards=[0.0], meta_reward=0.0,
                       terminated=end, truncated=False)  # fmt: skip
            batch = rec.take()
            reasm.ingest(batch)
            batches.append(batch)
            if end:
                rec.begin_episode(cam.reset())
    held = [
        (
            reasm.frames.slots((b.sim, b.incarnation), np.concatenate([b.stack, b.next_stack], 1))
            >= 0
        ).all()
        for b in batches[-n_keep:]
    ]
    return sum(held) / n_keep


def test_the_capacity_rule_keeps_every_frame_of_the_newest_transitions():
    k, sims, n_keep = 4, 3, 40
    assert held_fraction(2 * (n_keep + (k - 1) * sims), k, sims, n_keep) == 1.0
    assert held_fraction(n_keep, k, sims, n_keep) < 1.0  # the bound is not vacuous


def test_a_restarted_simulator_does_not_mix_its_old_frames_in():
    reasm = Reassembler(100)
    for incarnation, seed in ((1, 0), (2, 1)):
        rec, cam = ExperienceRecorder("sim-0", 2, incarnation=incarnation), StackingCamera(2, seed)
        obs = cam.reset()
        rec.begin_episode(obs)
        nxt = cam.step()
        rec.record(nxt, action=[0, 0], actor=0, rewards=[0.0], meta_reward=0.0,
                   terminated=False, truncated=False)  # fmt: skip
        out = reasm.ingest(rec.take())
        assert np.array_equal(out.image[0], obs["image"]), incarnation
    assert reasm.stats.lost_messages == 0


def test_a_change_of_frame_shape_is_a_protocol_error():
    reasm = Reassembler(10)
    for shape, ok in (((8, 8), True), ((4, 4), False)):
        rec, cam = (
            ExperienceRecorder("sim-0", 1, incarnation=len(shape) + shape[0]),
            StackingCamera(1, shape=shape),
        )
        rec.begin_episode(cam.reset())
        batch = rec.take()
        if ok:
            reasm.ingest(batch)
        else:
            with pytest.raises(ProtocolError, match="frames of shape"):
                reasm.ingest(batch)


def test_recording_without_an_episode_is_refused():
    rec = ExperienceRecorder("sim-0", 0)
    with pytest.raises(ProtocolError, match="begin_episode"):
        rec.record({"sensors": np.zeros(6)}, action=[0, 0], actor=0, rewards=[0.0],
                   meta_reward=0.0, terminated=False, truncated=False)  # fmt: skip
    rec.begin_episode({"sensors": np.zeros(6)})
    rec.record({"sensors": np.zeros(6)}, action=[0, 0], actor=0, rewards=[0.0],
               meta_reward=0.0, terminated=True, truncated=False)  # fmt: skip
    with pytest.raises(ProtocolError, match="begin_episode"):
        rec.record({"sensors": np.zeros(6)}, action=[0, 0], actor=0, rewards=[0.0],
                   meta_reward=0.0, terminated=False, truncated=False)  # fmt: skip


def test_sequence_numbers_count_up_from_zero_per_incarnation():
    rec = ExperienceRecorder("sim-0", 0)
    rec.begin_episode({"sensors": np.zeros(6)})
    seqs = []
    for _ in range(3):
        rec.record({"sensors": np.zeros(6)}, action=[0, 0], actor=0, rewards=[0.0],
                   meta_reward=0.0, terminated=False, truncated=False)  # fmt: skip
        seqs.append(rec.take().seq)
    assert seqs == [0, 1, 2] and rec.take() is None
