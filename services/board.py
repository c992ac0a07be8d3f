"""TensorBoard event files of a run: follow and compare runs in the tool RL researchers
already use.

Every process of a run writes its own folder of event files (``torch.utils.tensorboard``
``SummaryWriter``), so no two writers share a file:

```
runs/<run>/tb/learner/     step = the learner's update count
    learner/<name>           updates_per_s, achieved_u, target_u, replay_size, policy
                             lag (policy_lag_versions_mean/max, policy_lag_updates_mean/max),
                             inserts_per_s, episodes_per_s, waiting_fraction, ... (every
                             learner gauge), and every learner counter: episodes and
                             transitions_inserted (to read an update count as episodes),
                             lost_messages, rejected_experience, ...
    exploration/epsilon, exploration/sigma_<g>
    loss/<name>              the learner's update metrics (critic, actor, meta losses)
    q/<name>                 Q means: q_mean_<g> per head, q_mean, meta_q_mean
    health/<name>            network health on the probe states, at the update it was
                             measured (the rows of health.jsonl)
runs/<run>/tb/evaluator/   step = the global episode the test was taken at
    compound/success_rate, compound/reward_mean, compound/reward_std,
    compound/steps_mean, compound/crash_rate, compound/timeout_rate, compound/stuck_rate
    basic/<task>/reward_per_action (each actor's skill score, the p_g of eq 5.3),
    basic/<task>/steps_mean, basic/<task>/crash_rate, basic/reward_mean, ...
    <kind>/update_count      the learner update the tested weights come from
runs/<run>/tb/sim-<i>/     step = the global episode (the learner's count, from its status)
    sim/episode_return, sim/episode_steps   one point per finished episode
    sim/env_steps_per_s, sim/return_mean, sim/env_steps, sim/episodes, sim/credit_wait_s
```

Which tag a figure gets is its declared family (``hddpg/metrics.py``, ``figure_tag``),
never its name: a gauge or counter recorded in one line at the place that knows it
reaches the Metrics message and these files alike (``board=False``: the wire only).
One metrics message and one scalar per name agree exactly (float32 in the file): the
learner writes the figures of each Metrics message it publishes, at the update count
that message carries. ``[run].tensorboard = false`` turns the files off.

A learner resumed from a checkpoint older than its last events writes them with
``purge_step`` = its update count, so TensorBoard drops the orphaned points beyond it
instead of drawing two lines over each other.

``hddpg board`` (``tools/board.py``) starts TensorBoard over these folders.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from typing import Any

from hddpg.metrics import Family, Figure, Figures
from runstore.folder import RunFolder

log = logging.getLogger("board")

FLUSH_S = 5.0
"""How often the writer's thread flushes events to disk (TensorBoard sees them then)."""


def writer_name(service: str, instance: str) -> str:
    """``learner`` / ``evaluator`` for instance 0, else ``<service>-<instance>``;
    simulators always ``sim-<instance>``."""
    if service != "sim" and instance == "0":
        return service
    return f"{service}-{instance}"


class Board:
    """One process's TensorBoard writer in ``runs/<run>/tb/<name>`` — or nothing, when
    turned off (``[run].tensorboard = false``) or when tensorboard is not installed."""

    def __init__(
        self,
        folder: RunFolder,
        name: str,
        *,
        section: str | None = None,
        enabled: bool = True,
        purge_step: int | None = None,
    ) -> None:
        """``section``: the tag group of the process's own counters and gauges
        (``learner``, ``sim``; the writer's name by default)."""
        self.path = folder.path / "tb" / name
        self.section = section or name
        self.writer: Any = None
        if not enabled:
            return
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as e:  # a broken install must not stop the run
            log.warning("TensorBoard files off: %s (pip install tensorboard)", e)
            return
        self.writer = SummaryWriter(str(self.path), purge_step=purge_step, flush_secs=FLUSH_S)

    @classmethod
    def of_service(cls, ctx: Any, *, purge_step: int | None = None) -> Board:
        """The board of a service process (``services.runtime.ServiceContext``)."""
        name = writer_name(ctx.service, ctx.instance)
        enabled = ctx.experiment.run.tensorboard
        return cls(ctx.folder, name, section=ctx.service, enabled=enabled, purge_step=purge_step)

    @property
    def enabled(self) -> bool:
        return self.writer is not None

    def scalars(self, step: int, values: Mapping[str, float | None]) -> None:
        """Write ``tag -> value`` at ``step``; None and non-finite values are left out."""
        if self.writer is None:
            return
        for tag, value in values.items():
            if value is None:
                continue
            v = float(value)
            if math.isfinite(v):
                self.writer.add_scalar(tag, v, global_step=int(step))

    def figures(self, step: int, figures: Figures) -> None:
        """Write the figures recorded for TensorBoard at ``step``, each under its
        family's tag (``figure_tag``)."""
        self.scalars(step, figure_scalars(self.section, figures))

    def flush(self) -> None:
        if self.writer is not None:
            self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


# ------------------------------------------------------------ what each service writes


def figure_tag(section: str, figure: Figure) -> str:
    """A figure's tag, by its declared family (hddpg/metrics.py): the service's own
    counters and gauges under ``<section>/`` (``learner/``, ``sim/``), the others under
    their family (``loss/``, ``q/``, ``exploration/``, ``health/``)."""
    if figure.family in (Family.COUNTER, Family.GAUGE):
        return f"{section}/{figure.name}"
    return f"{figure.family}/{figure.name}"


def figure_scalars(section: str, figures: Figures) -> dict[str, float | None]:
    """``tag -> value`` of the figures recorded for TensorBoard (``board=True``)."""
    return {figure_tag(section, f): f.value for f in figures.figures() if f.board}


def eval_scalars(result: Any, task_names: tuple[str, ...] = ()) -> dict[str, float | None]:
    """One EvalResult: ``<kind>/success_rate``, reward mean and std, steps, its details
    (``crash_rate``; per task ``<task>/reward_per_action`` ...), and the update count."""
    kind = result.kind
    out: dict[str, float | None] = {
        f"{kind}/reward_mean": result.reward_mean,
        f"{kind}/reward_std": result.reward_std,
        f"{kind}/steps_mean": result.steps_mean,
        f"{kind}/update_count": result.update_count,
    }
    if result.success_rate is not None:
        out[f"{kind}/success_rate"] = result.success_rate
    for g, p in enumerate(result.actor_reward_per_action):
        name = task_names[g] if g < len(task_names) else f"actor_{g}"
        out[f"{kind}/{name}/reward_per_action"] = p
    for key, value in (result.details or {}).items():
        out[f"{kind}/{key.replace('.', '/')}"] = value
    return out
