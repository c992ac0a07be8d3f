"""The learner's replay: frames stored once, stacks rebuilt exactly, bounded memory,
balanced batches (§5.3.2), sequence gaps counted, checkpoint arrays round-trip."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.errors import ProtocolError
from protocol.recorder import ExperienceRecorder
from services.learner.replay import Replay
from services.sim import EnvConfig, make_env
from services.sim.units import thesis_to_env


def frame_obs(k: int, newest: int, reset: bool = False) -> dict[str, np.ndarray]:
    """An observation whose frames are constant images of their frame number (mod 251),
    so a rebuilt stack can be checked pixel by pixel."""
    ids = [newest] * k if reset else list(range(newest - k + 1, newest + 1))
    image = np.stack([np.full((64, 64), i % 251, np.uint8) for i in ids])
    return {"image": image, "sensors": np.full(6, float(newest), np.float32)}


def fill(
    replay: Replay,
    *,
    sim: str = "s0",
    transitions: int = 100,
    episode_steps: int = 10,
    k: int = 4,
    batch: int = 8,
    actors: int = 4,
    acting: int | None = None,
    recorder: ExperienceRecorder | None = None,
    skip_seq: set[int] | None = None,
) -> ExperienceRecorder:
    """Stream synthetic episodes through a real ExperienceRecorder into ``replay``."""
    rng = np.random.default_rng(1)
    rec = recorder
    if rec is None:  # a new simulator; a given recorder is always inside an episode
        rec = ExperienceRecorder(sim, frame_stack=k)
        rec.begin_episode(frame_obs(k, 0, reset=True) if k else {"sensors": np.zeros(6)})
    frame = rec.next_frame_id
    for _ in range(transitions):
        end = rec.step + 1 >= episode_steps
        obs = frame_obs(k, frame) if k else {"sensors": np.full(6, 1.0)}
        rec.record(
            obs,
            action=rng.uniform(-5, 5, 2),
            actor=int(rng.integers(acting or actors)),
            rewards=rng.random(actors).astype(np.float32),
            meta_reward=0.0,
            terminated=False,
            truncated=end,
        )
        frame += 1 if k else 0
        if end:
            rec.begin_episode(frame_obs(k, frame, reset=True) if k else {"sensors": np.zeros(6)})
            frame += 1 if k else 0
        if rec.pending >= batch:
            msg = rec.take()
            if skip_seq is None or msg.seq not in skip_seq:
                replay.add(msg)
    return rec


def make_replay(capacity=1000, k=4, balanced=False, actors=4, **kw) -> Replay:
    return Replay(
        capacity, frame_stack=k, n_rewards=actors, n_actors=actors, balanced=balanced, **kw
    )


def stack_ids(images: np.ndarray) -> np.ndarray:
    return images[:, :, 0, 0].astype(np.int64)


def test_sampled_stacks_are_the_frames_the_simulator_saw():
    replay = make_replay()
    fill(replay, transitions=300)
    batch = replay.sample(256)
    ids, next_ids = stack_ids(batch.image), stack_ids(batch.next_image)
    newest = batch.sensors[:, 0].astype(np.int64) % 251
    # s_t ends with the frame whose number the sensors carry; s_t+1 = s_t shifted by one
    assert np.array_equal(ids[:, -1], newest)
    assert np.array_equal(next_ids[:, :-1], ids[:, 1:])
    assert np.array_equal(next_ids[:, -1], batch.next_sensors[:, 0].astype(np.int64) % 251)
    # oldest first: the reset frame repeated, then consecutive frames ([f, f, f+1, f+2])
    steps = np.diff(ids, axis=1) % 251
    assert np.isin(steps, (0, 1)).all()
    assert (np.diff(steps, axis=1) >= 0).all()


def test_each_frame_is_stored_once():
    replay = make_replay(capacity=1000)
    fill(replay, transitions=200, episode_steps=10)
    # 200 transitions bring 200 new frames + one reset frame per episode (21 episodes)
    assert len(replay.frames) == 200 + 21
    assert len(replay) == 200
    assert replay.frames.pixels.shape == (replay.frame_capacity, 64, 64)


def test_real_environment_stacks_survive_the_trip_through_replay():
    env = make_env("ApproachObject", EnvConfig(image=True, max_steps=6))
    replay = make_replay(capacity=100)
    rec = ExperienceRecorder("real", frame_stack=4)
    observed = []
    obs, _ = env.reset(seed=3)
    rec.begin_episode(obs)
    rng = np.random.default_rng(0)
    for _ in range(20):
        action = rng.uniform(-2, 2, 2).astype(np.float32)
        nxt, _, terminated, truncated, info = env.step(thesis_to_env(action))
        rec.record(
            nxt,
            action=action,
            actor=0,
            rewards=info["rewards"],
            meta_reward=info["meta_reward"],
            terminated=terminated,
            truncated=truncated,
        )
        observed.append((obs["image"], nxt["image"], action))
        obs = nxt
        if terminated or truncated:
            obs, _ = env.reset()
            rec.begin_episode(obs)
        if rec.pending >= 4:
            replay.add(rec.take())
    env.close()
    held = len(replay)
    order = (replay.cursor - held + np.arange(held)) % replay.capacity
    for i, pos in enumerate(order):
        image, next_image, action = observed[i]
        stack = replay.stack_slots[pos]
        nxt = np.append(stack[1:], replay.next_slot[pos])
        assert np.array_equal(replay.frames.gather(stack), image)
        assert np.array_equal(replay.frames.gather(nxt), next_image)
        assert np.array_equal(replay.action[pos], action)


def test_capacity_bounds_transitions_and_keeps_the_newest():
    replay = make_replay(capacity=50)
    fill(replay, transitions=400)
    assert len(replay) == 50
    newest = replay.sensors[(replay.cursor - 1) % 50, 0]
    assert newest == replay.sensors.max()
    assert replay.nbytes < 50 * 1.2 * 4096 + 64 * 4 * 4096 + 50 * 200


def test_short_episodes_evict_transitions_whose_frames_are_gone():
    # two-step episodes bring 1.5 frames per transition, more than provisioned here
    replay = make_replay(capacity=200, frames_per_transition=0.2)
    fill(replay, transitions=2000, episode_steps=2, batch=4)
    assert replay.stats.evicted_by_frames > 0
    assert len(replay) < 200
    batch = replay.sample(512)
    newest = batch.sensors[:, 0].astype(np.int64) % 251
    assert np.array_equal(stack_ids(batch.image)[:, -1], newest)  # never a wrong frame


def test_balanced_batches_hold_the_same_number_of_each_actor():
    replay = make_replay(balanced=True)
    fill(replay, transitions=500)
    for size in (64, 66):
        counts = np.bincount(replay.sample(size).actor, minlength=4)
        assert counts.sum() == size
        assert counts.max() - counts.min() <= (0 if size % 4 == 0 else 1)


def test_balanced_sampling_waits_until_every_actor_has_acted():
    replay = make_replay(balanced=True, actors=4)
    fill(replay, transitions=50, acting=3)  # actor 3 never acted
    assert not replay.can_sample(16)
    fill(replay, transitions=50)
    assert replay.can_sample(16)


def test_balanced_index_follows_evictions():
    replay = make_replay(capacity=64, balanced=True)
    fill(replay, transitions=1000)
    assert replay.index.count.sum() == len(replay)
    for g in range(4):
        members = replay.index.members[g][: replay.index.count[g]]
        assert (replay.actor[members] == g).all()


def test_a_lost_message_is_counted_and_its_dependants_dropped():
    replay = make_replay()
    fill(replay, transitions=80, batch=8, skip_seq={3})
    assert replay.stats.lost_messages == 1
    # transitions of the next batches that refer back to frames of the lost one
    assert replay.stats.missing_frame_transitions > 0
    assert len(replay) == 80 - 8 - replay.stats.missing_frame_transitions


def test_a_repeated_message_is_dropped_whole():
    replay = make_replay()
    rec = ExperienceRecorder("s0", frame_stack=4)
    rec.begin_episode(frame_obs(4, 0, reset=True))
    for i in range(1, 9):
        rec.record(frame_obs(4, i), action=[0, 0], actor=0, rewards=[0] * 4, meta_reward=0.0,
                   terminated=False, truncated=False)  # fmt: skip
    msg = rec.take()
    replay.add(msg)
    replay.add(msg)
    assert replay.stats.duplicate_messages == 1
    assert replay.stats.lost_messages == 0
    assert len(replay) == 8


def test_a_batch_of_another_shape_is_refused_by_field():
    replay = make_replay(k=4, actors=4)
    other = make_replay(k=4, actors=3)
    rec = ExperienceRecorder("s0", frame_stack=4)
    rec.begin_episode(frame_obs(4, 0, reset=True))
    rec.record(frame_obs(4, 1), action=[0, 0], actor=0, rewards=[0, 0, 0], meta_reward=0.0,
               terminated=False, truncated=False)  # fmt: skip
    msg = rec.take()
    with pytest.raises(ProtocolError, match=r"ExperienceBatch\.rewards"):
        replay.check(msg)  # (the learner's entry check; add trusts what passed it)
    other.check(msg)
    other.add(msg)
    assert len(other) == 1


def test_image_free_replay_stores_no_frames():
    replay = make_replay(k=0)
    fill(replay, k=0, transitions=96)
    batch = replay.sample(32)
    assert batch.image is None and batch.next_image is None
    assert len(replay) == 96 and replay.frames is None


def test_state_arrays_restore_the_same_replay_and_later_batches_still_fit():
    replay = make_replay(capacity=300, balanced=True)
    rec = fill(replay, transitions=500)
    arrays = replay.state_arrays()
    assert all(a.dtype != object for a in arrays.values())
    restored = make_replay(capacity=300, balanced=True)
    restored.load_state_arrays({k: np.array(v) for k, v in arrays.items()})
    assert len(restored) == len(replay)
    order_a = (replay.cursor - len(replay) + np.arange(len(replay))) % 300
    order_b = np.arange(len(restored))
    assert np.array_equal(replay.sensors[order_a], restored.sensors[order_b])
    images_a = replay.frames.gather(replay.stack_slots[order_a])
    images_b = restored.frames.gather(restored.stack_slots[order_b])
    assert np.array_equal(images_a, images_b)
    assert restored.next_seq == replay.next_seq
    # the same simulator incarnation carries on: its next batch refers back to old frames
    fill(restored, transitions=16, recorder=rec)
    assert restored.stats.missing_frame_transitions == replay.stats.missing_frame_transitions
    assert restored.stats.lost_messages == 0
