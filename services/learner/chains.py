"""Which stored transition follows which: the links replay needs for n-step returns.

Replay holds transitions in the order batches arrive, and batches of several simulators
interleave, so "the next step of this episode" is not the next ring position. A
simulator's transitions do arrive in step order (PROTOCOL.md §Frame ids: an episode ends
with its ``terminated`` or ``truncated`` transition, the next one begins a new episode),
so within one ``(sim, incarnation)`` row i + 1 follows row i unless row i ended an
episode — across batches too, when no message between them was lost.

``Chains`` records, per ring position, the position of its successor and the *stamp*
(write number) that position had when linked. A position overwritten since carries
another stamp, so a stale link is seen without ever being cleared; what happened to a
successor's frames is replay's to check (``Replay.sample``).
"""

from __future__ import annotations

import numpy as np

Source = tuple[str, int]


class Chains:
    """Successor links over a replay ring of ``capacity`` positions."""

    def __init__(self, capacity: int) -> None:
        self.successor = np.full(capacity, -1, dtype=np.int64)
        self.successor_stamp = np.full(capacity, -1, dtype=np.int64)
        self.stamp = np.full(capacity, -1, dtype=np.int64)
        self.writes = 0
        self.tails: dict[Source, tuple[int, int]] = {}
        """Per source: (position, stamp) of its last stored transition, while that one did
        not end an episode and was the last row of its batch."""

    def add(
        self, source: Source, row_pos: np.ndarray, done: np.ndarray, *, contiguous: bool
    ) -> None:
        """Link one batch's rows, in order: ``row_pos[i]`` the ring position row i was
        written to (−1: dropped, which breaks the chain there), ``done[i]`` whether it
        ended an episode; ``contiguous``: no message of this source was lost since the
        last batch, so its tail may link to row 0."""
        kept = row_pos >= 0
        pos = row_pos[kept]
        self.stamp[pos] = self.writes + np.arange(len(pos))
        self.writes += len(pos)
        self.successor[pos] = -1
        tail = self.tails.pop(source, None)
        if tail is not None and contiguous and len(row_pos) and kept[0]:
            self._link(np.asarray([tail[0]]), np.asarray([row_pos[0]]), np.asarray([tail[1]]))
        if len(row_pos) > 1:
            a, b = row_pos[:-1], row_pos[1:]
            ok = (a >= 0) & (b >= 0) & ~done[:-1]
            self._link(a[ok], b[ok], self.stamp[a[ok]])
        if len(row_pos) and kept[-1] and not done[-1]:
            last = int(row_pos[-1])
            self.tails[source] = (last, int(self.stamp[last]))

    def _link(self, a: np.ndarray, b: np.ndarray, a_stamp: np.ndarray) -> None:
        live = self.stamp[a] == a_stamp  # the predecessor was not overwritten meanwhile
        a, b = a[live], b[live]
        self.successor[a] = b
        self.successor_stamp[a] = self.stamp[b]

    def next(self, pos: np.ndarray) -> np.ndarray:
        """Each position's successor still held in the ring (−1: none, or overwritten)."""
        nxt = self.successor[pos]
        ok = nxt >= 0
        ok[ok] = self.stamp[nxt[ok]] == self.successor_stamp[pos[ok]]
        return np.where(ok, nxt, -1)

    # -- checkpoints -------------------------------------------------------------------
    def rows(self, order: np.ndarray) -> np.ndarray:
        """For positions written out in ``order``: the index in ``order`` of each one's
        successor (−1: none)."""
        where = np.full(len(self.successor), -1, dtype=np.int64)
        where[order] = np.arange(len(order))
        nxt = self.next(order)
        return np.where(nxt >= 0, where[np.maximum(nxt, 0)], -1)

    def load(self, positions: np.ndarray, successor_rows: np.ndarray) -> None:
        """Refill from ``rows``: ``positions[r]`` is where saved row r now lives (−1: not
        kept)."""
        self.stamp[:] = -1
        self.successor[:] = -1
        held = positions >= 0
        self.stamp[positions[held]] = np.arange(int(held.sum()))
        self.writes = int(held.sum())
        nxt = np.where(successor_rows >= 0, positions[np.maximum(successor_rows, 0)], -1)
        ok = held & (nxt >= 0)
        a, b = positions[ok], nxt[ok]
        self.successor[a] = b
        self.successor_stamp[a] = self.stamp[b]
        self.tails.clear()
