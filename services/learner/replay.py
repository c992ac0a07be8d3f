"""The learner's one replay memory (§5.3.2: "all levels of hierarchy share a single
replay memory"), fed straight from ExperienceBatch messages.

Each camera frame is stored once, in a ``protocol.reassembly.FrameStore`` ring addressed
by ``(sim, incarnation, frame id)``; a transition keeps the ring slots of its k frames
and of the new frame of s_t+1 (``next_stack = stack[1:] + [new]``, PROTOCOL.md §Frame
ids), and the stacks are rebuilt only when a minibatch is sampled. So a k = 4 stack
costs one 4 KiB frame per transition, not eight.

Memory is bounded by ``capacity`` transitions and ``frame_capacity`` frames (by default
``1.1 × capacity``: one new frame per transition plus one reset frame per episode of
10 steps or more). Both rings evict their oldest entries; a transition whose oldest
frame has been overwritten is evicted too, so with very short episodes replay holds
fewer than ``capacity`` transitions rather than more memory.

Sampling is uniform over the transitions held, or *balanced* (h-DDPG, §5.3.2): M/G
transitions chosen by each actor, with ``agents.common.sampling.balanced_counts``
deciding the counts (M mod G leftover slots go to random distinct actors). A per-actor
index with O(1) insert and removal makes a balanced draw cost O(M), not O(capacity).

With ``n_step > 1`` (an n-step meta target, ``HDDPGConfig.meta_n_step``) replay also
links each transition to the next step of its episode (``services.learner.chains``) and
hands every minibatch its ``Batch.n_step``: the meta rewards of up to n steps and the
state after them. A chain stops at the episode's end, at a lost message, at a dropped
transition, and where the next step's frames are no longer held, so an n-step target is
never built across two episodes or from a state replay does not have.

Lost and duplicate messages are counted per ``(sim, incarnation)`` by sequence number
(``protocol.reassembly.SequenceTracker``, as every receiver counts them); a duplicate is
dropped whole, a transition whose frames are not held (sent in a lost
message, or evicted) is dropped and counted.

A batch is checked once, where it enters the learner process: the codec holds it to the
protocol, and ``check`` to this replay's widths (the learner service runs both on
Zenoh's thread). ``add`` trusts what it is given, and the learner trusts the minibatches
``sample`` makes (``Batch.checked``): their arrays are replay's own, of those widths.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from agents.common.batch import Batch, NStep
from agents.common.sampling import balanced_counts
from protocol.errors import ProtocolError
from protocol.messages import ExperienceBatch
from protocol.reassembly import FrameStore, ReceiveStats, SequenceTracker
from services.learner.chains import Chains


@dataclass
class ReplayStats(ReceiveStats):
    """Running counts of what ``add`` saw (monotone; checkpointed with the learner): a
    receiver's counts, the episode ends received, and the transitions evicted early
    because a frame they refer to was overwritten."""

    episodes: int = 0
    evicted_by_frames: int = 0


@dataclass(frozen=True)
class Added:
    """What one ``add`` stored: transitions kept, episode ends among them, their
    weights versions (for the policy-lag metric)."""

    transitions: int
    episodes: int
    weights_version: np.ndarray
    duplicate: bool = False


class ActorIndex:
    """Ring positions grouped by the actor that chose each transition.

    ``members[g][:count[g]]`` are actor g's positions; removal swaps the last member
    into the hole, so both operations are O(1) and a draw is one ``integers`` call.
    """

    def __init__(self, capacity: int, n_actors: int) -> None:
        self.n_actors = n_actors
        self.members = [np.zeros(16, dtype=np.int64) for _ in range(n_actors)]
        self.count = np.zeros(n_actors, dtype=np.int64)
        self.pos = np.full(capacity, -1, dtype=np.int64)
        self.actor_of = np.full(capacity, -1, dtype=np.int64)

    def add(self, positions: np.ndarray, actors: np.ndarray) -> None:
        for i, g in zip(positions.tolist(), actors.tolist(), strict=True):
            buf, c = self.members[g], int(self.count[g])
            if c == len(buf):
                buf = self.members[g] = np.concatenate([buf, np.zeros_like(buf)])
            buf[c] = i
            self.pos[i], self.actor_of[i] = c, g
            self.count[g] = c + 1

    def remove(self, positions: np.ndarray) -> None:
        for i in positions.tolist():
            g = int(self.actor_of[i])
            if g < 0:
                continue
            buf, p, last = self.members[g], int(self.pos[i]), int(self.count[g]) - 1
            moved = int(buf[last])
            buf[p] = moved
            self.pos[moved] = p
            self.count[g] = last
            self.pos[i], self.actor_of[i] = -1, -1

    def draw(self, g: int, k: int, rng: np.random.Generator) -> np.ndarray:
        return self.members[g][rng.integers(0, int(self.count[g]), size=k)]


class Replay:
    """Transitions from any number of simulators, each frame stored once.

    ``frame_stack`` is k on the wire (0: the image-free variant, no frames);
    ``n_rewards`` the reward vector's width G; ``n_actors`` the number of actors whose
    ids appear in ``actor`` (DQN: its four skills); ``n_step`` the most steps a
    minibatch's ``n_step`` columns span (1: none).
    """

    def __init__(
        self,
        capacity: int,
        *,
        frame_stack: int,
        n_rewards: int,
        n_actors: int,
        sensor_dim: int = 6,
        action_dim: int = 2,
        balanced: bool = False,
        frame_shape: tuple[int, int] = (64, 64),
        frames_per_transition: float = 1.1,
        n_step: int = 1,
        seed: int = 0,
    ) -> None:
        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1, got {capacity}")
        if n_step < 1:
            raise ValueError(f"replay n_step must be >= 1, got {n_step}")
        self.n_step = n_step
        self.chains = Chains(capacity) if n_step > 1 else None
        self.capacity = capacity
        self.k = frame_stack
        self.n_rewards, self.n_actors = n_rewards, n_actors
        self.sensor_dim, self.action_dim = sensor_dim, action_dim
        self.balanced = balanced
        self.frame_shape = tuple(frame_shape)
        self.rng = np.random.default_rng(seed)
        n = capacity
        self.sensors = np.zeros((n, sensor_dim), np.float32)
        self.next_sensors = np.zeros((n, sensor_dim), np.float32)
        self.action = np.zeros((n, action_dim), np.float32)
        self.actor = np.zeros(n, np.int64)
        self.rewards = np.zeros((n, n_rewards), np.float32)
        self.meta_reward = np.zeros(n, np.float32)
        self.terminated = np.zeros(n, np.bool_)
        self.truncated = np.zeros(n, np.bool_)
        self.stack_slots = np.zeros((n, frame_stack), np.int64)
        self.next_slot = np.zeros(n, np.int64)
        self.oldest_frame = np.zeros(n, np.int64)
        """Write number of the oldest frame a transition refers to (for eviction)."""
        self.cursor = 0
        self.size = 0
        self.index = ActorIndex(n, n_actors) if balanced else None
        self.frame_capacity = math.ceil(capacity * frames_per_transition) + 16 * max(1, self.k)
        self.frames = FrameStore(self.frame_capacity, self.frame_shape) if self.k else None
        self.frame_written = np.zeros(self.frame_capacity if self.k else 0, np.int64)
        """Per frame slot: the write number (0, 1, ...) of the frame it holds."""
        self.frame_keys: list[tuple[tuple[str, int], int] | None] = (
            [None] * self.frame_capacity if self.k else []
        )
        """Per frame slot: ``((sim, incarnation), frame id)`` of the frame it holds."""
        self.frames_written = 0
        self.sequences = SequenceTracker()
        self.stats = ReplayStats()

    def __len__(self) -> int:
        return self.size

    @property
    def next_seq(self) -> OrderedDict[tuple[str, int], int]:
        """The next ``seq`` expected from each simulator incarnation (``self.sequences``)."""
        return self.sequences.next_seq

    @property
    def nbytes(self) -> int:
        """Memory the replay's arrays can reach when full."""
        rings = (
            self.sensors, self.next_sensors, self.action, self.actor, self.rewards,
            self.meta_reward, self.terminated, self.truncated, self.stack_slots,
            self.next_slot, self.oldest_frame, self.frame_written,
        )  # fmt: skip
        pixels = self.frame_capacity * int(np.prod(self.frame_shape)) if self.k else 0
        return sum(a.nbytes for a in rings) + pixels

    # -- inserting ---------------------------------------------------------------------
    def check(self, batch: ExperienceBatch) -> None:
        """Raise ``ProtocolError`` unless a decoded batch's widths are this experiment's
        (frame stack and size, sensors, action, reward vector, actor ids): the part of the entry
        check that knows the experiment. Reads only what is fixed at construction, so it
        may run on any thread."""
        p = "ExperienceBatch"
        n = len(batch)
        if batch.frame_stack != self.k and (n or len(batch.frame_ids)):
            raise ProtocolError(f"{p}.stack", f"{self.k} frames per state", str(batch.frame_stack))
        if len(batch.frame_ids) and tuple(batch.frames.shape[1:]) != self.frame_shape:
            raise ProtocolError(
                f"{p}.frames", f"frames of {self.frame_shape}", str(batch.frames.shape[1:])
            )
        if not n:
            return
        if batch.sensors.shape[1] != self.sensor_dim:
            raise ProtocolError(
                f"{p}.sensors", f"{self.sensor_dim} values", str(batch.sensors.shape[1])
            )
        if batch.action.shape[1] != self.action_dim:
            raise ProtocolError(
                f"{p}.action", f"{self.action_dim} values (the agent's)", str(batch.action.shape[1])
            )
        if batch.rewards.shape[1] != self.n_rewards:
            raise ProtocolError(
                f"{p}.rewards", f"{self.n_rewards} rewards (the tasks)", str(batch.rewards.shape[1])
            )
        if batch.actor.max() >= self.n_actors:
            raise ProtocolError(
                f"{p}.actor", f"actor ids < {self.n_actors}", str(batch.actor.max())
            )

    def add(self, batch: ExperienceBatch) -> Added:
        """Store the frames and transitions of a batch that passed the entry check
        (the codec's and ``check``); it is not looked at again. A batch refused there
        never reaches replay, so its sequence number is a gap like a lost one's.
        """
        source = (batch.sim, int(batch.incarnation))
        st = self.stats
        if self.sequences.repeats(source, batch.seq):
            st.duplicate_messages += 1
            return Added(0, 0, np.zeros(0, np.int64), duplicate=True)
        lost = self.sequences.advance(source, batch.seq)
        st.lost_messages += lost
        st.messages += 1
        n = len(batch)
        keep = np.ones(n, dtype=bool)
        if self.k:
            self._put_frames(source, batch.frame_ids, batch.frames)
            slots = self.frames.slots(source, batch.stack)
            next_slot = self.frames.slots(source, batch.next_stack[:, -1]) if n else slots[:, 0]
            keep = (slots >= 0).all(axis=1) & (next_slot >= 0)
            st.missing_frame_transitions += int(n - keep.sum())
        rows = np.flatnonzero(keep)
        m = len(rows)
        episodes = int((batch.terminated | batch.truncated).sum())  # every received episode end
        if m:
            pos = (self.cursor + np.arange(m)) % self.capacity
            if self.size + m > self.capacity and self.index is not None:
                self.index.remove(pos[: self.size + m - self.capacity])
            self.sensors[pos] = batch.sensors[rows]
            self.next_sensors[pos] = batch.next_sensors[rows]
            self.action[pos] = batch.action[rows]
            self.actor[pos] = batch.actor[rows]
            self.rewards[pos] = batch.rewards[rows]
            self.meta_reward[pos] = batch.meta_reward[rows]
            self.terminated[pos] = batch.terminated[rows]
            self.truncated[pos] = batch.truncated[rows]
            if self.k:
                self.stack_slots[pos] = slots[rows]
                self.next_slot[pos] = next_slot[rows]
                refs = np.concatenate([slots[rows], next_slot[rows, None]], axis=1)
                self.oldest_frame[pos] = self.frame_written[refs].min(axis=1)
            if self.index is not None:
                self.index.add(pos, batch.actor[rows])
            self.cursor = int(pos[-1] + 1) % self.capacity
            self.size = min(self.capacity, self.size + m)
        if self.chains is not None:
            row_pos = np.full(n, -1, dtype=np.int64)
            if m:
                row_pos[rows] = pos
            done = np.asarray(batch.terminated | batch.truncated, dtype=np.bool_)
            self.chains.add(source, row_pos, done, contiguous=lost == 0)
        st.transitions += m
        st.episodes += episodes
        return Added(m, episodes, batch.weights_version[rows])

    def _put_frames(self, source: tuple[str, int], ids: np.ndarray, frames: np.ndarray) -> None:
        m = len(ids)
        if not m:
            return
        slots = self.frames.put(source, ids, frames)
        ids = ids[m - len(slots) :]
        first = self.frames_written + m - len(slots)
        self.frame_written[slots] = first + np.arange(len(slots))
        for slot, frame_id in zip(slots.tolist(), ids.tolist(), strict=True):
            self.frame_keys[slot] = (source, frame_id)
        self.frames_written += m
        self._evict_overwritten()

    def _evict_overwritten(self) -> None:
        """Drop the oldest transitions while their oldest frame has been overwritten."""
        horizon = self.frames_written - self.frame_capacity
        dropped = []
        while self.size:
            tail = (self.cursor - self.size) % self.capacity
            if self.oldest_frame[tail] >= horizon:
                break
            dropped.append(tail)
            self.size -= 1
        if dropped:
            self.stats.evicted_by_frames += len(dropped)
            if self.index is not None:
                self.index.remove(np.asarray(dropped, dtype=np.int64))

    # -- sampling ----------------------------------------------------------------------
    def can_sample(self, batch_size: int) -> bool:
        if self.size < 1:
            return False
        if self.index is not None:
            return batch_size >= self.n_actors and bool((self.index.count > 0).all())
        return True

    def sample(self, batch_size: int, rng: np.random.Generator | None = None) -> Batch:
        """A minibatch (balanced per actor when configured), stacks rebuilt from frames.

        ``rng`` draws it from another generator than the replay's own (a health probe
        must not change the training batches that follow)."""
        rng = self.rng if rng is None else rng
        idx = self._draw(batch_size, rng)
        horizon = self.frames_written - self.frame_capacity
        if self.k:
            stale = self.oldest_frame[idx] < horizon
            for _ in range(8):  # frames overwritten under a transition not yet evicted (rare)
                if not stale.any():
                    break
                idx[stale] = self._redraw(idx[stale], rng)
                stale = self.oldest_frame[idx] < horizon
            idx = idx[~stale]
            image, next_image = self._images(idx)
        else:
            image = next_image = None
        return Batch(  # replay's own arrays, of the widths ``check`` held every batch to
            image=image,
            sensors=self.sensors[idx],
            action=self.action[idx],
            actor=self.actor[idx],
            rewards=self.rewards[idx],
            meta_reward=self.meta_reward[idx],
            next_image=next_image,
            next_sensors=self.next_sensors[idx],
            terminated=self.terminated[idx],
            truncated=self.truncated[idx],
            n_step=self._n_step(idx, horizon) if self.chains is not None else None,
            checked=True,
        )

    def _images(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The stacks of s_t and s_t+1 of the transitions at ``idx``, from the frames."""
        assert self.frames is not None
        return self.frames.gather(self.stack_slots[idx]), self._next_images(idx)

    def _next_images(self, idx: np.ndarray) -> np.ndarray:
        """The stacks of s_t+1 (``next_stack = stack[1:] + [new]``) at ``idx``."""
        assert self.frames is not None
        stack = self.stack_slots[idx]
        return self.frames.gather(np.concatenate([stack[:, 1:], self.next_slot[idx, None]], 1))

    def _n_step(self, idx: np.ndarray, horizon: int) -> NStep[np.ndarray]:
        """Follow each transition's chain for up to ``n_step`` steps (module docstring)."""
        assert self.chains is not None
        b, n = len(idx), self.n_step
        rewards = np.zeros((b, n), np.float32)
        rewards[:, 0] = self.meta_reward[idx]
        steps = np.ones(b, np.int64)
        end = idx.copy()
        going = ~(self.terminated[idx] | self.truncated[idx])
        for j in range(1, n):
            nxt = np.where(going, self.chains.next(end), -1)
            ok = nxt >= 0
            if self.k:
                ok[ok] = self.oldest_frame[nxt[ok]] >= horizon
            if not ok.any():
                break
            at = nxt[ok]
            rewards[ok, j] = self.meta_reward[at]
            steps[ok] += 1
            end[ok] = at
            going = ok.copy()
            going[ok] = ~(self.terminated[at] | self.truncated[at])
        return NStep(
            meta_rewards=rewards,
            steps=steps,
            terminated=self.terminated[end],
            next_image=self._next_images(end) if self.k else None,
            next_sensors=self.next_sensors[end],
        )

    def _draw(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        if self.index is None:
            tail = self.cursor - self.size
            return (tail + rng.integers(0, self.size, size=batch_size)) % self.capacity
        counts = balanced_counts(batch_size, self.n_actors, rng)
        return np.concatenate([self.index.draw(g, int(k), rng) for g, k in enumerate(counts) if k])

    def _redraw(self, idx: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if self.index is None:
            return self._draw(len(idx), rng)
        return np.asarray(
            [self.index.draw(int(self.actor[i]), 1, rng)[0] for i in idx], dtype=np.int64
        )

    # -- checkpoints -------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        """Replay contents as plain arrays (``np.savez``; no objects, no pickle).

        Transitions are written oldest first, frames in the order they were received,
        each with its ``(sim, incarnation, id)`` so running simulators' later batches
        still find the frames they refer back to.
        """
        order = (self.cursor - self.size + np.arange(self.size)) % self.capacity
        out: dict[str, np.ndarray] = {
            "meta": np.asarray([self.capacity, self.k, self.n_rewards, self.sensor_dim]),
            "sensors": self.sensors[order],
            "next_sensors": self.next_sensors[order],
            "action": self.action[order],
            "actor": self.actor[order],
            "rewards": self.rewards[order],
            "meta_reward": self.meta_reward[order],
            "terminated": self.terminated[order],
            "truncated": self.truncated[order],
            "seq_sim": np.asarray([s for s, _ in self.next_seq], dtype=np.str_),
            "seq_incarnation": np.asarray([i for _, i in self.next_seq], dtype=np.uint64),
            "seq_next": np.asarray(list(self.next_seq.values()), dtype=np.int64),
        }
        if self.chains is not None:
            out["successor_row"] = self.chains.rows(order)
        if self.k:
            held = np.asarray(
                [s for s, key in enumerate(self.frame_keys) if key is not None], dtype=np.int64
            )
            held = held[np.argsort(self.frame_written[held], kind="stable")]
            keys = [self.frame_keys[s] for s in held.tolist()]
            new_slot = np.full(self.frame_capacity, -1, dtype=np.int64)
            new_slot[held] = np.arange(len(held))
            out.update(
                frame_sim=np.asarray([src[0] for src, _ in keys], dtype=np.str_),
                frame_incarnation=np.asarray([src[1] for src, _ in keys], dtype=np.uint64),
                frame_id=np.asarray([i for _, i in keys], dtype=np.int64),
                frame_pixels=self.frames.gather(held) if len(held) else np.zeros((0, 0, 0)),
                stack_frames=new_slot[self.stack_slots[order]],
                next_frame=new_slot[self.next_slot[order]],
            )
        return out

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Refill an empty replay from ``state_arrays`` (``ValueError`` if it does not fit)."""
        meta = [int(x) for x in arrays["meta"]]
        if meta[1:] != [self.k, self.n_rewards, self.sensor_dim]:
            raise ValueError(f"replay checkpoint has (k, G, S) = {meta[1:]}, expected "
                             f"{[self.k, self.n_rewards, self.sensor_dim]}")  # fmt: skip
        for s, i, nxt in zip(
            arrays["seq_sim"].tolist(),
            arrays["seq_incarnation"].tolist(),
            arrays["seq_next"].tolist(),
            strict=True,
        ):
            self.next_seq[(str(s), int(i))] = int(nxt)
        n = min(len(arrays["actor"]), self.capacity)
        first = len(arrays["actor"]) - n
        rows = slice(first, None)  # the newest n if capacity shrank
        slots = next_slot = None
        if self.k:
            new = self._load_frames(arrays)
            slots, next_slot = new[arrays["stack_frames"][rows]], new[arrays["next_frame"][rows]]
        pos = kept = np.arange(n)
        for name in ("sensors", "next_sensors", "action", "actor", "rewards", "meta_reward",
                     "terminated", "truncated"):  # fmt: skip
            getattr(self, name)[pos] = arrays[name][rows]
        if self.k:
            keep = (slots >= 0).all(axis=1) & (next_slot >= 0)
            pos = kept = pos[keep]
            self.stack_slots[: len(pos)] = slots[keep]
            self.next_slot[: len(pos)] = next_slot[keep]
            refs = np.concatenate([slots[keep], next_slot[keep, None]], axis=1)
            self.oldest_frame[: len(pos)] = self.frame_written[refs].min(axis=1)
            for name in ("sensors", "next_sensors", "action", "actor", "rewards",
                         "meta_reward", "terminated", "truncated"):  # fmt: skip
                arr = getattr(self, name)
                arr[: len(pos)] = arr[pos]
            n = len(pos)
        if self.chains is not None:  # a checkpoint without links: n-step starts afresh
            saved = len(arrays["actor"])
            where = np.full(saved, -1, dtype=np.int64)  # saved row -> its position now
            where[first + kept] = np.arange(n)
            links = arrays["successor_row"] if "successor_row" in arrays else np.full(saved, -1)
            self.chains.load(where, np.asarray(links, dtype=np.int64))
        self.size, self.cursor = n, n % self.capacity
        if self.index is not None:
            self.index.add(np.arange(n), self.actor[:n])

    def _load_frames(self, arrays: dict[str, np.ndarray]) -> np.ndarray:
        """Put the saved frames back in their order (the newest ``frame_capacity`` of them);
        returns the map from a saved frame's index (-1: none) to its new slot."""
        sims, incs = arrays["frame_sim"].tolist(), arrays["frame_incarnation"].tolist()
        ids, pixels = arrays["frame_id"], arrays["frame_pixels"]
        total = len(ids)
        new = np.full(total + 1, -1, dtype=np.int64)  # new[-1]: "not held" stays -1
        start = max(0, total - self.frame_capacity)
        while start < total:
            source = (str(sims[start]), int(incs[start]))
            end = start + 1
            while end < total and (sims[end], incs[end]) == (sims[start], incs[start]):
                end += 1
            self._put_frames(source, ids[start:end], pixels[start:end])
            new[start:end] = self.frames.slots(source, ids[start:end])
            start = end
        return new
