"""Figures recorded where they are computed, each with the family it belongs to.

A service (or a learner's ``update``) records one figure in one call, ``record(name,
value, family)``, at the line that knows it; publishing routes every figure by its
family, never by its name (SB3's ``logger.record("train/loss", value)``, Acme's loggers):

| family        | Metrics message (wire)     | TensorBoard tag (services/board.py) |
|---------------|----------------------------|-------------------------------------|
| ``COUNTER``   | ``counters[name]``         | ``<service>/<name>``                |
| ``GAUGE``     | ``gauges[name]``           | ``<service>/<name>``                |
| ``EXPLORATION`` | ``gauges[name]``         | ``exploration/<name>``              |
| ``LOSS``      | ``gauges["loss.<name>"]``  | ``loss/<name>``                     |
| ``Q``         | ``gauges["q.<name>"]``     | ``q/<name>``                        |
| ``HEALTH``    | ``gauges["health.<name>"]`` | ``health/<name>``                  |

A figure recorded with ``board=False`` travels on the wire only (plumbing such as a
weights checksum, which no one plots). This module sits on the bottom floor so that
``agents/`` can declare its update metrics' families without importing a service.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from enum import StrEnum


class Family(StrEnum):
    """What a figure is: which section of a Metrics message, which TensorBoard group."""

    COUNTER = "counter"
    """A monotone total (updates, episodes, messages lost): ``Metrics.counters``."""
    GAUGE = "gauge"
    """A current value of the service itself (a rate, a queue depth, a version)."""
    EXPLORATION = "exploration"
    """The exploration the agent is told to use: ε, σ_g (§5.3)."""
    LOSS = "loss"
    """A loss of the latest update (critic, actor, meta critic)."""
    Q = "q"
    """A mean Q-value of the latest update (per head, overall, meta)."""
    HEALTH = "health"
    """Network health on the probe states (agents/common/health.py)."""


COUNTER, GAUGE, EXPLORATION = Family.COUNTER, Family.GAUGE, Family.EXPLORATION
LOSS, Q, HEALTH = Family.LOSS, Family.Q, Family.HEALTH
"""The families by their names, so that a record reads ``record("episodes", n, COUNTER)``."""

WIRE_PREFIX: dict[Family, str] = {Family.LOSS: "loss.", Family.Q: "q.", Family.HEALTH: "health."}
"""The families whose gauges carry their family in their wire name (services/README.md)."""


@dataclass(frozen=True)
class Figure:
    """One recorded value; ``board``: whether it is also drawn in TensorBoard."""

    name: str
    value: float | None
    family: Family
    board: bool = True

    @property
    def wire_name(self) -> str:
        """The name in the Metrics message: ``loss.critic_loss``, ``epsilon``."""
        return WIRE_PREFIX.get(self.family, "") + self.name


class Figures(Mapping[str, float | None]):
    """Figures in the order they were recorded, read as ``name -> value``. A name is one
    figure: recorded again it keeps its place and takes the new value, and it may not
    change family (two families' figures of one name would be one key here, two on the
    wire: a slip, not a choice)."""

    def __init__(self) -> None:
        self._figures: dict[str, Figure] = {}

    def record(self, name: str, value: float | None, family: Family, *, board: bool = True) -> None:
        old = self._figures.get(name)
        if old is not None and old.family is not family:
            raise ValueError(f"figure {name!r} recorded as {family}, already a {old.family}")
        self._figures[name] = Figure(name, value, family, board)

    def record_each(
        self, values: Mapping[str, float | None], family: Family, *, board: bool = True
    ) -> None:
        """Several figures of one family (a ``take()`` of a window, a table of rejects)."""
        for name, value in values.items():
            self.record(name, value, family, board=board)

    def include(self, other: Figures, *, board: bool | None = None) -> None:
        """Every figure of ``other`` (a learner's update metrics), with their families;
        ``board`` overrides theirs (False: already drawn elsewhere)."""
        for f in other.figures():
            self.record(f.name, f.value, f.family, board=f.board if board is None else board)

    def figures(self) -> Iterator[Figure]:
        return iter(self._figures.values())

    def family(self, name: str) -> Family:
        return self._figures[name].family

    def counters(self) -> dict[str, float]:
        """The ``Metrics.counters`` of these figures (a counter with no value is left out)."""
        return {
            f.wire_name: f.value
            for f in self.figures()
            if f.family is Family.COUNTER and f.value is not None
        }

    def gauges(self) -> dict[str, float | None]:
        """The ``Metrics.gauges`` of these figures: every family but ``COUNTER``."""
        return {f.wire_name: f.value for f in self.figures() if f.family is not Family.COUNTER}

    def __getitem__(self, name: str) -> float | None:
        return self._figures[name].value

    def __iter__(self) -> Iterator[str]:
        return iter(self._figures)

    def __len__(self) -> int:
        return len(self._figures)

    def __repr__(self) -> str:
        inner = ", ".join(f"{f.name}={f.value!r} ({f.family})" for f in self.figures())
        return f"Figures({inner})"
