"""The receiving side of experience: messages in, (s_t, a_t, r_t, s_t+1) out.

``FrameStore`` keeps the most recent frames of every simulator in one preallocated
ring (bounded memory, oldest evicted first) addressed by ``(source, frame id)``, where
a source is ``(sim, incarnation)``. ``SequenceTracker`` follows each source's sequence
numbers. ``Reassembler`` feeds each ExperienceBatch's new frames into the store, counts
lost and duplicated messages with a tracker, and returns the batch's transitions with the
k-frame stacks of s_t and s_t+1 rebuilt as ``(n, k, H, W)`` uint8 images (oldest frame
first, CONTRACTS.md).

The learner's replay uses ``FrameStore`` directly to keep each frame once, and a
``SequenceTracker`` as ``hddpg protocol check`` does. A store
of capacity C keeps every frame still referenced by the last N transitions when
C ≥ 2 · (N + (k − 1) · number of simulators): a transition brings at most two new
frames (the reset frame and the next frame) and refers back at most k − 1 frames of its
own simulator (PROTOCOL.md §Frame ids).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Hashable
from dataclasses import dataclass
from itertools import repeat
from typing import cast

import numpy as np

from hddpg.transitions import TransitionColumns
from protocol.errors import ProtocolError
from protocol.messages import ExperienceBatch

Source = tuple[str, int]
"""(sim id, incarnation): the scope in which frame ids and sequence numbers are unique."""


class FrameStore:
    """A bounded ring of frames addressed by ``(source, frame_id)``.

    The pixel array is allocated once, at the first ``put``, as ``(capacity, H, W)``
    uint8; all frames must share that shape. Each source has its own ``frame id → slot``
    dict, so a batch's frames are stored and looked up with a few C-level dict
    operations and one copy of the pixels, not a Python step per frame.
    """

    def __init__(self, capacity: int, frame_shape: tuple[int, int] | None = None) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.frame_shape = frame_shape
        self.pixels: np.ndarray | None = None
        self._slot_of: dict[Hashable, dict[int, int]] = {}  # source -> frame id -> slot
        self._owner: list[Hashable | None] = [None] * capacity  # the source held at each slot
        self._id_at: list[int] = [0] * capacity  # and its frame id
        self._count = 0
        self._cursor = 0

    def __len__(self) -> int:
        return self._count

    def put(self, source: Hashable, ids: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """Store ``frames[i]`` as ``(source, ids[i])``, evicting the oldest; return the slots."""
        ids = np.asarray(ids, dtype=np.int64)
        m = len(ids)
        if m == 0:
            return np.zeros(0, dtype=np.int64)
        shape = tuple(frames.shape[1:])
        if self.pixels is None:
            self.frame_shape = self.frame_shape or shape
            self.pixels = np.zeros((self.capacity, *self.frame_shape), dtype=np.uint8)
        if shape != tuple(self.frame_shape or ()):
            raise ProtocolError(
                "ExperienceBatch.frames", f"frames of shape {self.frame_shape}", f"{shape}"
            )
        if m > self.capacity:  # only the newest `capacity` frames can be kept
            ids, frames, m = ids[-self.capacity :], frames[-self.capacity :], self.capacity
        start = self._cursor
        first = min(m, self.capacity - start)  # slots start.. up to the ring's end, then 0..
        runs = [(start, start + first)] + ([(0, m - first)] if first < m else [])
        id_list = ids.tolist()
        done = 0
        for lo, hi in runs:
            self._forget(lo, hi)
            held = self._slot_of.setdefault(source, {})
            before = len(held)
            part = id_list[done : done + hi - lo]
            self._owner[lo:hi] = [source] * (hi - lo)
            self._id_at[lo:hi] = part
            held.update(zip(part, range(lo, hi), strict=True))  # an id stored again: moved
            self._count += len(held) - before
            self.pixels[lo:hi] = frames[done : done + hi - lo]
            done += hi - lo
        self._cursor = (start + m) % self.capacity
        return (start + np.arange(m)) % self.capacity

    def _forget(self, lo: int, hi: int) -> None:
        """Drop the frames held in slots lo..hi-1 from their sources' dicts."""
        owners, ids = self._owner[lo:hi], self._id_at[lo:hi]
        first = owners[0]
        held = self._slot_of.get(first) if owners.count(first) == len(owners) else None
        if held is not None and list(map(held.get, ids)) == list(range(lo, hi)):
            for frame_id in ids:  # the usual case: one source's frames, none moved since
                del held[frame_id]
            self._count -= hi - lo
            if not held:
                del self._slot_of[first]
            return
        for slot, source, frame_id in zip(range(lo, hi), owners, ids, strict=True):
            if source is None:
                continue
            held = self._slot_of.get(source)
            if held is not None and held.get(frame_id) == slot:  # (not moved since)
                del held[frame_id]
                self._count -= 1
                if not held:
                    del self._slot_of[source]

    def slots(self, source: Hashable, ids: np.ndarray) -> np.ndarray:
        """The slot of each ``(source, id)`` (same shape as ``ids``), -1 where not held."""
        ids = np.asarray(ids, dtype=np.int64)
        held = self._slot_of.get(source)
        if ids.size == 0 or not held:
            return np.full(ids.shape, -1, dtype=np.int64)
        low, high = int(ids.min()), int(ids.max())
        if high - low < 2 * ids.size + 16:  # a few consecutive ids (stacks): a small table
            table = np.fromiter(map(held.get, range(low, high + 1), repeat(-1)), np.int64)
            looked_up: np.ndarray = table[ids - low]
            return looked_up
        unique, inverse = np.unique(ids, return_inverse=True)
        found = np.fromiter(map(held.get, unique.tolist(), repeat(-1)), np.int64, len(unique))
        looked_up = found[inverse].reshape(ids.shape)
        return looked_up

    def gather(self, slots: np.ndarray) -> np.ndarray:
        """The frames at ``slots`` (any shape), as a new ``(*slots.shape, H, W)`` array."""
        if self.pixels is None:
            raise LookupError("the frame store holds no frames yet")
        frames: np.ndarray = self.pixels[slots]
        return frames


@dataclass(frozen=True, eq=False)
class Transitions(TransitionColumns[np.ndarray]):
    """Reassembled transitions of one batch: ``hddpg.transitions.TransitionColumns`` (the
    columns ``agents.common.batch.Batch`` has too), and which simulator sent them, with
    each transition's event, episode, step and weights version.

    ``image``/``next_image`` are ``(n, k, H, W)`` uint8 (oldest frame first), or None in
    the image-free variant. When every transition of the batch is kept, the other
    arrays are the batch's own (read-only views of the message when it was decoded):
    ``np.array(x)`` gives a writable copy.
    """

    sim: str
    event: tuple[str | None, ...]
    episode: np.ndarray
    step: np.ndarray
    weights_version: np.ndarray


MAX_SOURCES = 4096
"""Simulator incarnations whose sequence numbers a receiver remembers (oldest forgotten)."""


class SequenceTracker:
    """The next ``seq`` expected from each source ``(sim, incarnation)`` (PROTOCOL.md
    §ExperienceBatch: 0 for an incarnation's first batch, then +1 per batch).

    ``repeats(source, seq)`` says a batch comes again (or late, after a newer one); a
    receiver drops it whole. Otherwise ``advance(source, seq)`` takes it as the source's
    newest and returns how many batches were lost before it (0 for a source's first).
    Every receiver of experience counts with one: the ``Reassembler``, the learner's
    replay and ``hddpg protocol check``. ``next_seq`` holds the most recently heard
    ``max_sources`` sources (None: all), in the order they were last heard.
    """

    def __init__(self, max_sources: int | None = MAX_SOURCES) -> None:
        self.max_sources = max_sources
        self.next_seq: OrderedDict[Source, int] = OrderedDict()

    def expected(self, source: Source) -> int | None:
        """The ``seq`` the next batch of ``source`` should carry; None if never heard."""
        return self.next_seq.get(source)

    def repeats(self, source: Source, seq: int) -> bool:
        expected = self.next_seq.get(source)
        return expected is not None and seq < expected

    def advance(self, source: Source, seq: int) -> int:
        """Take ``seq`` (not a repeat) as the newest of ``source``; the batches lost before it."""
        expected = self.next_seq.get(source)
        self.next_seq[source] = int(seq) + 1
        self.next_seq.move_to_end(source)
        if self.max_sources is not None:
            while len(self.next_seq) > self.max_sources:
                self.next_seq.popitem(last=False)
        return 0 if expected is None else int(seq - expected)


@dataclass
class ReceiveStats:
    """Running counts of a receiver of experience (the ``Reassembler``; the learner's
    replay counts these and more): batches taken, transitions kept, batches lost (the
    sequence gaps after a source's first batch) and repeated (dropped whole), and
    transitions dropped because their frames were not held."""

    messages: int = 0
    transitions: int = 0
    lost_messages: int = 0
    duplicate_messages: int = 0
    missing_frame_transitions: int = 0


class Reassembler:
    """Turns a stream of ExperienceBatch messages (from any number of simulators) into Transitions.

    Sequence numbers are tracked per ``(sim, incarnation)``: a gap counts as lost
    messages, a repeat (or an older one) is a duplicate and is dropped whole. A
    transition whose frames are not all in the store (evicted, or sent in a lost
    message) is dropped and counted in ``missing_frame_transitions``; nothing raises for
    a well-formed message.
    """

    def __init__(
        self, frame_capacity: int = 10_000, frame_shape: tuple[int, int] | None = None
    ) -> None:
        self.frames = FrameStore(frame_capacity, frame_shape)
        self.sequences = SequenceTracker()
        self.stats = ReceiveStats()

    def ingest(self, batch: ExperienceBatch) -> Transitions:
        """Store the batch's frames and return its transitions with stacked images."""
        source: Source = (batch.sim, int(batch.incarnation))
        st = self.stats
        if self.sequences.repeats(source, batch.seq):
            st.duplicate_messages += 1
            return self._select(batch, np.zeros(len(batch), dtype=bool), None, None)
        self.frames.put(source, batch.frame_ids, batch.frames)  # raises on a frame-shape change
        st.lost_messages += self.sequences.advance(source, batch.seq)
        st.messages += 1
        n, k = len(batch), batch.frame_stack
        if n == 0 or k == 0:
            st.transitions += n
            return self._select(batch, None, None, None)
        # both stacks at once: one lookup, one gather into (2, n, k, H, W)
        slots = self.frames.slots(source, np.stack((batch.stack, batch.next_stack)))
        held = cast("np.ndarray", (slots >= 0).all(axis=(0, 2)))
        kept = int(held.sum())
        st.missing_frame_transitions += n - kept
        st.transitions += kept
        keep = None if kept == n else held
        images = self.frames.gather(slots if keep is None else slots[:, keep])
        return self._select(batch, keep, images[0], images[1])

    @staticmethod
    def _select(
        batch: ExperienceBatch,
        keep: np.ndarray | None,
        image: np.ndarray | None,
        next_image: np.ndarray | None,
    ) -> Transitions:
        """The kept rows (``keep`` None: all of them, the batch's own arrays, not copied)."""
        if batch.frame_stack and image is None:  # no frames: empty stacks of the right shape
            h, w = batch.frames.shape[1:] if len(batch.frames) else (0, 0)
            image = next_image = np.zeros((0, batch.frame_stack, h, w), dtype=np.uint8)
        columns = {name: getattr(batch, name) for name in _COLUMNS}
        event = batch.event
        if keep is not None:
            columns = {name: arr[keep] for name, arr in columns.items()}
            event = tuple(e for e, kept in zip(event, keep.tolist(), strict=True) if kept)
        return Transitions(
            sim=batch.sim, image=image, next_image=next_image, event=event, **columns
        )


_COLUMNS = ("sensors", "action", "actor", "rewards", "meta_reward", "next_sensors",
            "terminated", "truncated", "episode", "step", "weights_version")  # fmt: skip
