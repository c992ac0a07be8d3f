"""An update's independent branches, side by side on a second thread.

h-DDPG's update is a small graph, not a line: the target networks' forward pass does
not need the online shared maps, and the meta critic's step touches none of the
parameters the basic critic's and actors' steps read or write (§5.2's ownership). On a
learner with one torch thread, running one branch on a worker thread while the caller
runs the other uses a second core the single-threaded ops leave idle; torch releases
the GIL inside every op, so the two run truly in parallel. Because the branches share
no parameters the result is bit-identical to running them one after the other
(``tests/agents/test_branches.py``).

Sequential is the default: ``Branches(parallel=False).submit`` defers the function
until its result is asked for, so the update runs in the order its text is written.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager, suppress
from typing import Generic, Protocol, TypeVar

import torch

T = TypeVar("T")
T_co = TypeVar("T_co", covariant=True)


class Pending(Protocol[T_co]):
    """A branch's result: ``result()`` waits for it (and re-raises what it raised)."""

    def result(self) -> T_co: ...


class Deferred(Generic[T]):
    """Runs ``fn`` on the first ``result()``, in the caller's thread."""

    def __init__(self, fn: Callable[[], T]) -> None:
        self._fn: Callable[[], T] | None = fn
        self._value: T

    def result(self) -> T:
        if self._fn is not None:
            self._value, self._fn = self._fn(), None
        return self._value


def _worker_settings() -> None:
    """The worker thread flushes subnormals as the caller does (``configure_cpu``): the
    flag lives in each thread's floating-point control register, not the process."""
    torch.set_flush_denormal(True)


class Branches:
    """``submit(fn)`` → ``fn()``'s pending result: started on the worker thread when
    ``parallel``, else run when asked for. The worker starts on first use and ends with
    ``close``."""

    def __init__(self, parallel: bool = False) -> None:
        self.parallel = parallel
        self._pool: ThreadPoolExecutor | None = None

    def submit(self, fn: Callable[[], T]) -> Pending[T]:
        if not self.parallel:
            return Deferred(fn)
        if self._pool is None:
            self._pool = ThreadPoolExecutor(
                1, thread_name_prefix="update-branch", initializer=_worker_settings
            )
        return self._pool.submit(fn)

    @contextmanager
    def beside(self, fn: Callable[[], T]) -> Iterator[Pending[T]]:
        """``fn`` beside the block: its pending result, to take after the block. If the
        block raises, a started branch is waited for (it must not run on into the next
        update) and a deferred one never runs."""
        pending = self.submit(fn)
        try:
            yield pending
        except BaseException:
            if not isinstance(pending, Deferred):
                with suppress(Exception):
                    pending.result()
            raise

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __getstate__(self) -> dict[str, object]:  # deepcopy/pickle: the setting, not the thread
        return {"parallel": self.parallel, "_pool": None}
