"""The learner service: ONE thread of learning wired to Zenoh (ARCHITECTURE.md §3).

Zenoh's callback threads only decode messages (bounded by ``protocol.limits``) and
``put_nowait`` them into bounded queues — a full queue drops and counts, and credit
keeps it from filling. Everything else happens on the thread that calls ``run``:

    loop: ingest every queued batch → apply evaluation results → update if the rate
          limiter allows (else wait ≤ 50 ms for experience) → weights every K updates
          → status (≤ every 0.5 s, and whenever credit grows) → metrics → checkpoint

Streams (PROTOCOL.md §Streams): subscribes ``experience/*`` and ``eval/*``; publishes
``weights`` and ``control/exploration`` through latched publishers (``.../latest``
answered at once for late joiners), ``learner/status``, ``metrics/learner/<instance>``
and holds ``alive/learner/<instance>``; follows the simulators' ``alive/sim/*`` tokens
(a killed simulator is logged and counted as gone at once, a restarted one as joined).

The learner publishes ExplorationControl (PROTOCOL.md: learner → sims): σ_g by eq 5.3
from each basic EvalResult's per-actor reward per action (``set_test_performance``,
which also anneals the actors' learning rates, §5.2), and ε by the agent's schedule in
global environment steps (republished as it moves by ≥ 0.01).
"""

from __future__ import annotations

import json
import logging
import os
import queue
import time
from pathlib import Path

import torch
import zenoh

from agents.common import health
from agents.common.device import configure_cpu
from hddpg.errors import HddpgError
from hddpg.metrics import COUNTER, EXPLORATION, GAUGE, HEALTH, Figures
from hddpg.provenance import provenance
from protocol.codec import encode
from protocol.errors import ProtocolError
from protocol.messages import (
    EvalResult,
    ExperienceBatch,
    ExplorationControl,
    LearnerStatus,
    Weights,
    compact_weights,
)
from protocol.streams import LatchedPublisher, declare_alive, declare_publisher
from runstore.checkpoint import VersionReservation, load_newest, save_checkpoint
from services.board import Board
from services.learner.core import LearnerCore
from services.runtime import (
    Declared,
    Members,
    MetricsReporter,
    RateMeter,
    Rejects,
    Service,
    ServiceContext,
    StopSignal,
    decode_or_count,
    derive_seed,
)

log = logging.getLogger("learner")

WAIT_FOR_EXPERIENCE_S = 0.05
EPSILON_STEP = 0.01
CONTROL_REPEAT_S = 2.0
"""The control stream is DROP (PROTOCOL.md §Streams): its latest value is put again this
often, so a simulator whose link dropped one has it within this time of the link's return."""


def default_torch_threads() -> int:
    """All cores but one (simulators need some), at least one."""
    return max(1, (os.cpu_count() or 2) - 1)


class LearnerService(Service):
    log = log

    def __init__(self, ctx: ServiceContext, stop: StopSignal) -> None:
        super().__init__(ctx, stop)
        self.no_replay = bool(ctx.options.get("no_replay", False))
        exp = ctx.experiment
        self.settings = exp.learner
        configure_cpu(self.settings.torch_threads or default_torch_threads())
        torch.manual_seed(derive_seed(exp.run.seed, "learner"))
        self.core = LearnerCore(
            exp, device=self.settings.device, seed=derive_seed(exp.run.seed, "replay")
        )
        self.experience: queue.Queue[ExperienceBatch] = queue.Queue(self.settings.queue_size)
        self.evals: queue.Queue[EvalResult] = queue.Queue(64)
        self.rejected_experience = Rejects(log, "experience")
        self.rejected_eval = Rejects(log, "eval result")
        self.reservation = VersionReservation(ctx.folder.checkpoints / "reserved.json")
        self.provenance = provenance(exp.source, exp.run.seed)
        """Where this learner's checkpoints come from (each manifest's ``provenance``)."""
        self.republish_restored = False
        self.weights_published = 0
        self.checkpoints_written = 0
        self._last_epsilon: float | None = None
        self._last_sigma: tuple[float, ...] | None = None
        self._last_eval: EvalResult | None = None
        self._control_repeat_at = 0.0
        self._status_limit = -(2**62)
        self.credit_step = self.settings.status_credit_step or exp.sim.batch_size
        self._next_status = 0.0
        self._last_status = -1.0
        self._next_checkpoint = time.monotonic() + self.settings.checkpoint_every_s
        self._next_health = time.monotonic() + self.settings.health_every_s
        self.health = Figures()
        """The latest health measurement: in every Metrics message until the next one."""
        self._health_warnings: list[str] = []
        self._waiting_s = 0.0
        self.waited_s = 0.0
        """Total seconds the learner thread waited for experience (a metrics counter)."""
        self._busy_since = time.monotonic()
        self.damaged: list[Path] = []
        """Checkpoints the resume found damaged: kept for the user, never rotated away."""
        self._resume()
        self._meters = {  # from the restored totals: a resumed run's first rate is real
            "updates": RateMeter(start=self.core.update_count),
            "inserts": RateMeter(start=self.core.transitions_inserted),
            "episodes": RateMeter(start=self.core.episodes),
        }
        self.board = Board.of_service(ctx, purge_step=self.core.update_count or None)
        """TensorBoard files: the metrics and health at the update count (services/board.py)."""

    # -- start-up ----------------------------------------------------------------------
    def _resume(self) -> None:
        """Restore the newest complete checkpoint of the run folder, if there is one, and
        choose the first weights version so versions rise strictly across restarts.

        Every checkpoint is verified before it is used; a damaged newer one is skipped
        with a warning (and kept). When checkpoints exist and none can be used, this
        raises ``CheckpointError`` naming them: the run is never restarted from zero.
        ``--no-replay`` resumes the newest state without reading its replay file."""
        replay_wanted = self.settings.checkpoint_replay and not self.no_replay

        def skipped(path: Path, reason: str) -> None:
            self.damaged.append(path)
            log.warning("checkpoint %s is damaged, falling back to an older one: %s",
                        path.name, reason)  # fmt: skip

        ckpt = load_newest(self.ctx.folder.checkpoints, replay=replay_wanted, on_skip=skipped)
        state = ckpt.state if ckpt else {}
        if ckpt is not None:
            if self.damaged:
                log.warning("resuming from %s, not the newest %s", ckpt.path.name,
                            self.damaged[0].name)  # fmt: skip
            if self.no_replay and self.settings.checkpoint_replay:
                log.warning("--no-replay: resuming from %s with an empty replay", ckpt.path.name)
            try:
                self.core.restore(state, ckpt.replay)
            except (ValueError, KeyError, HddpgError) as e:
                raise HddpgError(f"cannot resume from {ckpt.path}: {e}") from None
            log.info(
                "resumed from %s: update %d, weights version %d, %d transitions, %d episodes",
                ckpt.path.name,
                self.core.update_count,
                self.core.weights_version,
                self.core.transitions_inserted,
                self.core.episodes,
            )
        for name, version in (
            ("weights", self.core.weights_version),
            ("control", self.core.control_version),
        ):
            highest = self.reservation.highest(name)
            unchanged = state.get("clean") and state.get("reserved", {}).get(name) == highest
            if ckpt is not None and unchanged and name == "weights":
                self.republish_restored = True  # nothing published since: same version again
            elif highest > version:
                setattr(self.core, f"{name}_version", highest)  # skip what may have been used
            self.reservation.bump(name)

    # -- Zenoh callbacks (decode and hand over only) ----------------------------------
    def _on_experience(self, sample: zenoh.Sample) -> None:
        """The one check of a batch: the codec's (the protocol), then its key's simulator
        and the experiment's widths (``Replay.check``); replay and learner trust it."""
        key_sim = str(sample.key_expr).rsplit("/", 1)[-1]
        limits, replay = self.ctx.experiment.limits, self.core.replay

        def fits(msg: ExperienceBatch) -> None:
            if msg.sim != key_sim:
                raise ProtocolError("ExperienceBatch.sim", f"the key's sim {key_sim!r}", msg.sim)
            replay.check(msg)

        msg = decode_or_count(sample, ExperienceBatch, limits, self.rejected_experience, fits)
        if msg is None:
            return
        try:
            self.experience.put_nowait(msg)
        except queue.Full:
            self.rejected_experience.count("queue_full", f"{self.experience.maxsize} queued")

    def _on_sim(self, kind: str, name: str, alive: int) -> None:
        """A simulator's liveliness token came or went (a killed process's at once)."""
        log.info("simulator %s %s (%d alive)", name, "joined" if kind == "join" else "left", alive)

    def _on_eval(self, sample: zenoh.Sample) -> None:
        msg = decode_or_count(sample, EvalResult, self.ctx.experiment.limits, self.rejected_eval)
        if msg is None:
            return
        try:
            self.evals.put_nowait(msg)
        except queue.Full:
            self.rejected_eval.count("queue_full")

    # -- the service: what it declares, its loop ----------------------------------------
    def declare(self, session: zenoh.Session, declared: Declared) -> None:
        keys = self.ctx.keys
        self.sims = declared.keep(Members(session, f"{keys.prefix}/alive/sim/*", self._on_sim))
        self.weights_pub = declared.keep(LatchedPublisher(session, keys, "weights"))
        self.control_pub = declared.keep(LatchedPublisher(session, keys, "control"))
        self.status_pub = declared.keep(declare_publisher(session, "status", keys.status))
        self.metrics = MetricsReporter(session, self.ctx, self.settings.metrics_period_s)
        declared.keep(session.declare_subscriber(keys.all_experience, self._on_experience))
        declared.keep(session.declare_subscriber(keys.all_eval, self._on_eval))
        declared.keep(declare_alive(session, keys, "learner", self.ctx.instance))

    def loop(self, session: zenoh.Session) -> None:
        ctx = self.ctx
        log.info(
            "learner %s of run %s: %s on %s%s, replay %d (min %d), U = %g, session %s",
            ctx.instance,
            ctx.run_id,
            ctx.experiment.agent.algorithm,
            self.core.learner.device,
            " (update branches overlapped on 2 threads)" if self.core.overlap else "",
            self.core.replay.capacity,
            self.core.rate.min_size,
            self.core.rate.updates_per_insert,
            ctx.session.describe(),
        )
        self._publish_weights(restored=self.republish_restored)
        self._publish_control(force=True)
        self._publish_status(force=True)
        while not self.stop.is_set():
            self._step()
        self._shutdown()

    def release(self) -> None:
        self.board.close()
        self.core.close()

    def _step(self) -> None:
        core = self.core
        can_update = core.may_update()
        self._ingest(wait_s=0.0 if can_update else WAIT_FOR_EXPERIENCE_S)
        self._apply_evals()
        if core.may_update():
            core.update()
            if core.update_count % self.settings.publish_every_updates == 0:
                self._publish_weights()
                self._measure_health()
        self._publish_status()
        if self.metrics.due():
            self._publish_metrics()
        self._publish_control()
        if time.monotonic() >= self._next_checkpoint:
            self._checkpoint(clean=False)

    def _ingest(self, wait_s: float) -> None:
        """Insert every queued batch; if none is queued, wait up to ``wait_s`` for one."""
        try:
            if wait_s > 0:
                t = time.monotonic()
                first = self.experience.get(timeout=wait_s)
                self._waiting_s += time.monotonic() - t
            else:
                first = self.experience.get_nowait()
        except queue.Empty:
            if wait_s > 0:
                self._waiting_s += wait_s
            return
        batch: ExperienceBatch | None = first
        while batch is not None:
            self.core.ingest(batch)  # checked on arrival (``_on_experience``)
            try:
                batch = self.experience.get_nowait()
            except queue.Empty:
                batch = None

    def _apply_evals(self) -> None:
        while True:
            try:
                result = self.evals.get_nowait()
            except queue.Empty:
                return
            if result.kind != "basic":
                continue
            p = result.actor_reward_per_action
            if len(p) != self.core.learner.n_actors:
                self.rejected_eval.count(
                    "actors", f"{len(p)} actors, expected {self.core.learner.n_actors}"
                )
                continue
            self.core.learner.set_test_performance(p)
            self._last_eval = result
            log.info(
                "test performance p_g = %s at global episode %d", list(p), result.global_episode
            )
            self._publish_control(force=True)

    # -- publications ------------------------------------------------------------------
    def _publish_weights(self, *, restored: bool = False) -> None:
        core = self.core
        if restored:
            version, updates, arrays = core.current_weights()
        else:
            version, updates, arrays = core.next_weights()
        self.reservation.use("weights", version)
        if self.settings.weights_dtype == "float16":
            arrays = compact_weights(arrays)
        self.weights_pub.put(Weights(version, updates, arrays, time_s=time.time()))
        self.weights_published += 1
        self._publish_status(force=True)

    def _publish_control(self, *, force: bool = False) -> None:
        core = self.core
        sigma, epsilon = core.exploration()
        eps_moved = epsilon is not None and (
            self._last_epsilon is None or abs(epsilon - self._last_epsilon) >= EPSILON_STEP
        )
        if not force and sigma == self._last_sigma and not eps_moved:
            if time.monotonic() >= self._control_repeat_at and self.control_pub.republish():
                self._control_repeat_at = time.monotonic() + CONTROL_REPEAT_S
            return
        core.control_version += 1
        self.reservation.use("control", core.control_version)
        ev = self._last_eval
        self.control_pub.put(
            ExplorationControl(
                version=core.control_version,
                sigma=sigma,
                epsilon=epsilon,
                eval_weights_version=ev.weights_version if ev else None,
                eval_update_count=ev.update_count if ev else None,
                eval_global_episode=ev.global_episode if ev else None,
                time_s=time.time(),
            )
        )
        self._last_sigma, self._last_epsilon = sigma, epsilon
        self._control_repeat_at = time.monotonic() + CONTROL_REPEAT_S

    def status(self) -> LearnerStatus:
        core = self.core
        return LearnerStatus(
            update_count=core.update_count,
            transitions_inserted=core.transitions_inserted,
            insert_limit=core.insert_limit,
            replay_size=len(core.replay),
            ready=core.warm and core.weights_version > 0,
            weights_version=core.weights_version,
            replay_capacity=core.replay.capacity,
            time_s=time.time(),
            episodes=core.episodes,
        )

    def _publish_status(self, *, force: bool = False) -> None:
        """At least every ``status_period_s``; sooner when the credit limit grew by a
        simulator batch (simulators out of credit wait for it: granting it in batch-sized
        steps keeps their messages full), but not more often than ``min_status_gap_s``."""
        now = time.monotonic()
        limit = self.core.insert_limit
        moved = limit - self._status_limit >= self.credit_step
        soon = now - self._last_status >= self.settings.min_status_gap_s
        if not (force or now >= self._next_status or (moved and soon)):
            return
        self._status_limit, self._last_status = limit, now
        self._next_status = now + self.settings.status_period_s
        self.status_pub.put(encode(self.status()))

    def _measure_health(self) -> None:
        """Network health at a weights publish, at most every ``health_every_s``."""
        every = self.settings.health_every_s
        now = time.monotonic()
        if not every or now < self._next_health:
            return
        self._next_health = now + every
        values = self.core.measure_health()
        if not values:
            return
        self.health = Figures()
        self.health.record_each(values, HEALTH)
        warnings = health.warnings(values)
        if warnings != self._health_warnings:
            for w in warnings:
                log.warning("health at update %d: %s", self.core.update_count, w)
            self._health_warnings = warnings
        row = {
            "updates": self.core.update_count,
            "episodes": self.core.episodes,
            "transitions": self.core.transitions_inserted,
            "time_s": time.time(),
            **values,
            "warnings": warnings,
        }
        with self.ctx.folder.health_log.open("a") as f:
            f.write(json.dumps(row) + "\n")
        self.board.figures(row["updates"], self.health)

    def _publish_metrics(self) -> None:
        """The learner's figures, each recorded with its family (``hddpg/metrics.py``):
        one Metrics message, and the same figures in TensorBoard at the update count."""
        core, st = self.core, self.core.replay.stats
        now = time.monotonic()
        busy = max(now - self._busy_since, 1e-9)
        waiting = min(1.0, self._waiting_s / busy)
        self.waited_s += self._waiting_s
        self._busy_since, self._waiting_s = now, 0.0
        m = Figures()
        m.record("updates", core.update_count, COUNTER)
        m.record("transitions_inserted", core.transitions_inserted, COUNTER)
        m.record("episodes", core.episodes, COUNTER)
        m.record("messages", st.messages, COUNTER)
        m.record("lost_messages", st.lost_messages, COUNTER)
        m.record("duplicate_messages", st.duplicate_messages, COUNTER)
        m.record("missing_frame_transitions", st.missing_frame_transitions, COUNTER)
        m.record("evicted_by_frames", st.evicted_by_frames, COUNTER)
        m.record("weights_published", self.weights_published, COUNTER)
        m.record("checkpoints", self.checkpoints_written, COUNTER)
        m.record("sims_joined", self.sims.joined, COUNTER)
        m.record("sims_left", self.sims.left, COUNTER)
        m.record("waited_for_experience_s", self.waited_s, COUNTER)
        m.record("rejected_experience", self.rejected_experience.total(), COUNTER)
        m.record("rejected_eval", self.rejected_eval.total(), COUNTER)
        m.record_each(self.rejected_experience.as_counters("rejected_experience"), COUNTER)
        m.record_each(self.rejected_eval.as_counters("rejected_eval"), COUNTER)
        m.record("updates_per_s", self._meters["updates"].rate(core.update_count), GAUGE)
        m.record("inserts_per_s", self._meters["inserts"].rate(core.transitions_inserted), GAUGE)
        m.record("episodes_per_s", self._meters["episodes"].rate(core.episodes), GAUGE)
        m.record("replay_size", len(core.replay), GAUGE)
        m.record("replay_capacity", core.replay.capacity, GAUGE)
        m.record("achieved_u", core.rate.achieved, GAUGE)
        m.record("target_u", core.rate.updates_per_insert, GAUGE)
        m.record("credit", max(0, core.insert_limit - core.transitions_inserted), GAUGE)
        m.record("queue_depth", self.experience.qsize(), GAUGE)
        m.record("alive_sims", self.sims.count(), GAUGE)
        m.record("waiting_fraction", waiting, GAUGE)
        m.record("weights_version", core.weights_version, GAUGE)
        sigma, epsilon = core.exploration()
        m.record("epsilon", epsilon, EXPLORATION)
        m.record_each(core.lag.take(), GAUGE)
        for g, s in enumerate(sigma):
            m.record(f"sigma_{g}", s, EXPLORATION)
        m.include(core.last_losses)  # losses and Q means, as the learner declared them
        m.include(self.health, board=False)  # in TensorBoard at the update it was measured
        self.metrics.publish(m)
        self.board.figures(core.update_count, m)

    # -- checkpoints and shutdown ------------------------------------------------------
    def _checkpoint(self, *, clean: bool) -> None:
        t = time.monotonic()
        state = self.core.state()
        state["clean"] = clean
        state["reserved"] = dict(self.reservation.reserved)
        replay = self.core.replay.state_arrays() if self.settings.checkpoint_replay else None
        path = save_checkpoint(
            self.ctx.folder.checkpoints,
            state,
            replay=replay,
            keep=self.settings.keep_checkpoints,
            protect=self.damaged,
            provenance=self.provenance,
        )
        self.checkpoints_written += 1
        self._next_checkpoint = time.monotonic() + self.settings.checkpoint_every_s
        self._next_health = time.monotonic() + self.settings.health_every_s
        self.health = Figures()
        self._health_warnings: list[str] = []
        log.info(
            "checkpoint %s: update %d, weights version %d (%.2f s)",
            path.name,
            self.core.update_count,
            self.core.weights_version,
            time.monotonic() - t,
        )

    def _shutdown(self) -> None:
        """Take what is queued, publish the final weights, write the final checkpoint."""
        self._ingest(wait_s=0.0)
        core = self.core
        if core.current_weights_update_count != core.update_count:
            self._publish_weights()
        self._checkpoint(clean=True)
        self._publish_status(force=True)
        self._publish_metrics()
        log.info(
            "final: %d updates, %d transitions, %d episodes, achieved U %s",
            core.update_count,
            core.transitions_inserted,
            core.episodes,
            "n/a" if core.rate.achieved is None else f"{core.rate.achieved:.3f}",
        )
