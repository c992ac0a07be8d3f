"""The simulator service: one environment acting on the latest weights, streaming
experience to the learner (PROTOCOL.md §Writing your own simulator, done our way).

Per process: one env (``services.sim.registry.make_experiment_env``), one policy of the experiment's
algorithm (``agents.registry``), one ``ExperienceRecorder``, stepped by the
``ActingLoop`` of ``services.sim.loop`` (no Zenoh there); this module gives it its
Zenoh-backed seams — ``InboxWeights``, ``CreditSink``, ``ControlInbox``. Acting follows
the thesis:

- multi-DDPG: the policy's actors take turns, one per episode (Algorithm 4.1);
- h-DDPG: the meta critic picks the actor ε-greedily at every step (Algorithm 5.1);
- OU noise per actor with the σ_g of the latest ExplorationControl (eq 5.3), ε from
  the same message; DQN: ε-greedy over its four skills; DDPG: OU with its σ.

Flow: fetch the latest weights (``get`` weights/latest, retried until
``[sim].weights_timeout_s``) and control before the first step; between steps, swap in
a newer Weights (decoded on Zenoh's thread, loaded here; a refused one — bad checksum,
wrong shapes, stale version — is counted by reason and logged once); apply a new
ExplorationControl at the next episode; send a batch every ``[sim].batch_size``
transitions and at each episode end, but only within the credit of the latest
LearnerStatus (``protocol.backpressure.CreditGate``): out of credit, the simulator stops
stepping until the next status.

Seeds: ``derive_seed(run seed, "sim", sim id)`` seeds the env's first reset and the
policy's exploration, so every simulator explores differently and reproducibly.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable

import zenoh

from agents.common.device import configure_cpu
from agents.core import Policy
from hddpg.errors import HddpgError
from hddpg.metrics import COUNTER, EXPLORATION, GAUGE, Figures
from protocol.backpressure import CreditGate
from protocol.codec import encode
from protocol.errors import ProtocolError
from protocol.limits import Limits
from protocol.messages import ExperienceBatch, ExplorationControl, LearnerStatus
from protocol.recorder import ExperienceRecorder
from protocol.streams import declare_alive, declare_publisher, get_latest, has_subscribers
from services.board import Board
from services.inbox import WEIGHTS_GET_TIMEOUT_S, Latest, WeightsInbox, weights_shapes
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
from services.sim.loop import ActingLoop, Control, Step, first_episode_seeded
from services.sim.registry import make_experiment_env

log = logging.getLogger("sim")

REPAIR_AFTER_S = 0.5
"""A status naming newer weights than the inbox got for this long: a missed put. (Over
a slow or busy link the router drops most weights puts (DROP): the repair is then how
weights arrive, so it is prompt and never blocks the acting loop; docs/NETWORK.md.)"""


# ------------------------------------------------------------ the loop's Zenoh seams


class InboxWeights:
    """Weights from the ``weights`` stream (the inbox, decoded on Zenoh's thread),
    repaired by a ``get`` of ``weights/latest`` when the learner's status has named a
    newer version than the inbox holds for ``REPAIR_AFTER_S``.

    The ``get`` runs on a thread of its own, one at a time: the simulator keeps acting
    on the weights it has while the newest crosses a slow link, and a link that cannot
    carry every version gets the newest one each time it is free (latest-value: versions
    published meanwhile are skipped, never queued)."""

    def __init__(
        self, inbox: WeightsInbox, gate: CreditGate, session: zenoh.Session, latest_key: str
    ) -> None:
        self.inbox, self.gate, self.session, self.latest_key = inbox, gate, session, latest_key
        self._behind_since: float | None = None
        self._fetching: threading.Thread | None = None
        self.repairs = 0
        """``get``s of weights/latest after a missed put (the ``weights_repairs`` counter)."""

    def load_newest(self, policy: Policy) -> int:
        if self.inbox.load_into(policy) is None:
            self._repair()
        return self.inbox.version

    def _repair(self) -> None:
        status = self.gate.status
        known = max(self.inbox.version, self.inbox.refused_version)
        if status is None or status.weights_version <= known:
            self._behind_since = None
            return
        if self._fetching is not None and self._fetching.is_alive():
            return
        now = time.monotonic()
        if self._behind_since is None:
            self._behind_since = now
        elif now - self._behind_since > REPAIR_AFTER_S:
            self._behind_since = None
            self.repairs += 1
            self._fetching = threading.Thread(target=self._fetch, name="weights-repair",
                                              daemon=True)  # fmt: skip
            self._fetching.start()

    def _fetch(self) -> None:
        try:
            self.inbox.fetch(self.session, self.latest_key, timeout_s=WEIGHTS_GET_TIMEOUT_S)
        except Exception as e:  # the session closing under it at shutdown
            log.debug("weights repair failed: %r", e)


class CreditSink:
    """Experience to ``experience/<sim>`` within this simulator's share of the credit of
    the latest LearnerStatus (``CreditGate``); ``idle`` runs while it waits for more
    (the service's metrics keep flowing)."""

    def __init__(
        self,
        gate: CreditGate,
        cond: threading.Condition,
        publisher: zenoh.Publisher,
        limits: Limits,
        idle: Callable[[], None],
    ) -> None:
        self.gate, self.cond, self.publisher, self.limits = gate, cond, publisher, limits
        self.idle = idle

    def may_step(self, pending: int) -> bool:
        """Its share covers what it holds plus one more step."""
        with self.cond:
            return self.gate.allowance > pending

    def wait(self, pending: int) -> None:
        with self.cond:
            if self.gate.allowance <= pending:
                self.cond.wait(0.1)  # a status notifies
        self.idle()

    def accepting(self) -> bool:
        """While no learner subscribes (it is restarting, or the router is away) nothing
        is put — Zenoh would drop it unseen — and the recorder keeps it: it is bounded
        by this simulator's credit, which stops the stepping when used up or stale."""
        return has_subscribers(self.publisher)

    def send(self, batch: ExperienceBatch) -> None:
        self.publisher.put(encode(batch, self.limits))
        with self.cond:
            self.gate.sent(len(batch))
        log.debug("sent seq %d: %d transitions", batch.seq, len(batch))


class ControlInbox:
    """ExplorationControl from ``control/exploration``: checked and handed over on
    Zenoh's thread, taken at the next episode; a stale version is refused and counted."""

    def __init__(self, n_actors: int, limits: Limits, rejects: Rejects) -> None:
        self.n_actors, self.limits, self.rejects = n_actors, limits, rejects
        self.latest = Latest()
        self.version = 0
        """The version of the control the policy took last (0: none yet)."""
        self._before = 0

    def on_sample(self, sample: zenoh.Sample) -> None:
        msg = decode_or_count(sample, ExplorationControl, self.limits, self.rejects, self._check)
        if msg is not None:
            self.offer(msg)

    def _check(self, msg: ExplorationControl) -> None:
        """σ for every actor (or one for all, or none: no OU noise); else refused here,
        on Zenoh's thread, rather than failing in the policy at the next episode."""
        n = self.n_actors
        if msg.sigma and len(msg.sigma) not in (1, n):
            raise ProtocolError("ExplorationControl.sigma", f"0, 1 or {n} values", len(msg.sigma))

    def offer(self, msg: ExplorationControl) -> None:
        with self.latest.cond:
            held = self.latest.value.version if self.latest.value is not None else 0
            known = max(held, self.version)
            self.latest.offer(msg, msg.version > known)
        if msg.version < known:
            self.rejects.count("stale", f"control version {msg.version} < newest {known}")

    def take(self, env_steps: int) -> Control | None:
        with self.latest.cond:
            msg = self.latest.take()
            if msg is None:
                return None
            self._before, self.version = self.version, msg.version
        return Control(tuple(msg.sigma) or None, msg.epsilon, msg.version)

    def refused(self, control: Control, error: HddpgError) -> None:
        """What ``_check`` cannot see: the policy keeps the last one."""
        with self.latest.cond:
            self.version = self._before
        self.rejects.count("ExplorationControl", error)


# ------------------------------------------------------------ the service


class SimService(Service):
    log = log

    def __init__(self, ctx: ServiceContext, stop: StopSignal) -> None:
        super().__init__(ctx, stop)
        exp = ctx.experiment
        self.settings = exp.sim
        self.sim_id = ctx.instance
        configure_cpu(self.settings.torch_threads)
        self.seed = derive_seed(exp.run.seed, "sim", self.sim_id)
        spec = exp.spec
        self.env = make_experiment_env(exp)
        self.policy = exp.agent.make_policy(spec.obs_spec, device="cpu")
        self.policy.seed(self.seed)
        self.recorder = ExperienceRecorder(self.sim_id, frame_stack=spec.wire_frame_stack)
        self.gate = CreditGate()
        self.gate_lock = threading.Condition()
        self.weights = WeightsInbox(log, exp.limits, weights_shapes(self.policy))
        self.rejects = Rejects(log, "message")
        self.control = ControlInbox(self.policy.n_actors, exp.limits, self.rejects)
        self._steps_meter = RateMeter()
        self.board = Board.of_service(ctx)
        """TensorBoard files: returns and steps/s at the global episode (services/board.py)."""

    def _on_status(self, sample: zenoh.Sample) -> None:
        msg = decode_or_count(sample, LearnerStatus, self.ctx.experiment.limits, self.rejects)
        if msg is None:
            return
        with self.gate_lock:
            self.gate.on_status(msg, alive_sims=max(1, self.members.count()))
            self.gate_lock.notify_all()

    def declare(self, session: zenoh.Session, declared: Declared) -> None:
        keys = self.ctx.keys
        self.members = declared.keep(Members(session, f"{keys.prefix}/alive/sim/*"))
        declared.keep(declare_alive(session, keys, "sim", self.sim_id))
        self.publisher = declared.keep(
            declare_publisher(session, "experience", keys.experience(self.sim_id))
        )
        declared.keep(session.declare_subscriber(keys.status, self._on_status))
        declared.keep(session.declare_subscriber(keys.weights, self.weights.on_sample))
        declared.keep(session.declare_subscriber(keys.control, self.control.on_sample))
        self.metrics = MetricsReporter(session, self.ctx, self.settings.metrics_period_s)
        self.inbox_weights = InboxWeights(self.weights, self.gate, session, keys.weights_latest)
        self.acting = ActingLoop(
            self.env,
            self.policy,
            self.recorder,
            weights=self.inbox_weights,
            sink=CreditSink(
                self.gate,
                self.gate_lock,
                self.publisher,
                self.ctx.experiment.limits,
                idle=self._metrics_if_due,
            ),
            control=self.control,
            reset_seed=first_episode_seeded(self.seed),
            batch_size=self.settings.batch_size,
            to_env=self.ctx.experiment.spec.action.to_env,
        )

    def loop(self, session: zenoh.Session) -> None:
        ctx = self.ctx
        log.info(
            "sim %s of run %s: %s on %s, seed %d, incarnation %d, session %s",
            self.sim_id,
            ctx.run_id,
            ctx.experiment.agent.algorithm,
            ctx.experiment.env.scenario,
            self.seed,
            self.recorder.incarnation,
            ctx.session.describe(),
        )
        if self._first_weights(session):
            self.acting.run(self.stop.is_set, self._after_step)
        self._flush()
        self._publish_metrics()

    def release(self) -> None:
        self.env.close()
        self.board.close()

    def farewell(self) -> str:
        a = self.acting
        return (f"stopped after {a.steps} steps, {a.episodes} episodes; "
                f"{a.transitions_sent} transitions sent in {a.batches} batches")  # fmt: skip

    def _first_weights(self, session: zenoh.Session) -> bool:
        """Wait for the learner's weights (and control) before the first step."""
        keys = self.ctx.keys
        deadline = time.monotonic() + self.settings.weights_timeout_s
        while not self.stop.is_set():
            self.weights.fetch(session, keys.weights_latest, timeout_s=WEIGHTS_GET_TIMEOUT_S)
            if self.weights.load_into(self.policy) is not None:
                break
            if time.monotonic() > deadline:
                log.error(
                    "no weights on %s after %.0f s; is the learner running?",
                    keys.weights_latest,
                    self.settings.weights_timeout_s,
                )
                return False
            self.stop.wait(0.2)
        else:
            return False
        with contextlib.suppress(ProtocolError):
            msg = get_latest(session, keys.control_latest, ExplorationControl, timeout_s=2.0)
            if msg is not None:
                self.control.offer(msg)
        log.info("acting on weights version %d", self.weights.version)
        return True

    def _after_step(self, step: Step) -> None:
        if step.done:  # one point per episode (tools/outcomes.py reads them)
            episode = Figures()
            episode.record("episode_return", step.episode_return, GAUGE)
            episode.record("episode_steps", step.episode_steps, GAUGE)
            self.board.figures(self.global_episode(), episode)
        self._metrics_if_due()

    def _flush(self) -> None:
        """Send what is held (at shutdown: a bounded overshoot of less than one batch)."""
        with contextlib.suppress(Exception):
            self.acting.send()
        if self.recorder.pending:
            log.warning("%d transitions not sent: no learner subscribed", self.recorder.pending)

    def _metrics_if_due(self) -> None:
        if self.metrics.due():
            self._publish_metrics()

    def _publish_metrics(self) -> None:
        """The simulator's figures, each with its family (``hddpg/metrics.py``): all in the
        Metrics message; in TensorBoard (``sim/``) those not marked ``board=False``."""
        a = self.acting
        m = Figures()
        m.record("env_steps", a.steps, COUNTER)
        m.record("episodes", a.episodes, COUNTER)
        m.record("batches_sent", a.batches, COUNTER, board=False)
        m.record("transitions_sent", a.transitions_sent, COUNTER, board=False)
        m.record("credit_wait_s", a.wait_s, COUNTER)
        m.record("weights_rejected", self.weights.rejects.total(), COUNTER, board=False)
        m.record("weights_received", self.weights.delivery.total, COUNTER, board=False)
        m.record("weights_repairs", self.inbox_weights.repairs, COUNTER, board=False)
        m.record("rejected", self.rejects.total(), COUNTER, board=False)
        events = {f"events.{k}": v for k, v in a.events.items()}
        m.record_each(events, COUNTER, board=False)
        m.record_each(self.weights.rejects.as_counters("weights_rejected"), COUNTER, board=False)
        m.record_each(self.rejects.as_counters("rejected"), COUNTER, board=False)
        m.record("env_steps_per_s", self._steps_meter.rate(a.steps), GAUGE)
        m.record("weights_version", self.weights.version, GAUGE, board=False)
        m.record("weights_update_count", self.weights.update_count, GAUGE, board=False)
        m.record("weights_checksum", self.weights.checksum, GAUGE, board=False)
        m.record("pending_transitions", self.recorder.pending, GAUGE, board=False)
        m.record("control_version", self.control.version, GAUGE, board=False)
        m.record("return_mean", a.return_mean(), GAUGE)
        m.record("credit", self.gate.allowance, GAUGE, board=False)
        m.record("alive_sims", self.members.count(), GAUGE, board=False)
        exploration = a.exploration
        sigma = (exploration.sigma or ()) if exploration is not None else ()
        epsilon = exploration.epsilon if exploration is not None else None
        m.record("epsilon", epsilon, EXPLORATION, board=False)  # the learner's board has it
        m.record_each(self.weights.delivery.take(), GAUGE, board=False)
        for g, s in enumerate(sigma):
            m.record(f"sigma_{g}", s, EXPLORATION, board=False)
        self.metrics.publish(m)
        self.board.figures(self.global_episode(), m)

    def global_episode(self) -> int:
        """The run's global episode count, as the learner's latest status says (0 before
        the first status)."""
        status = self.gate.status
        return status.episodes if status is not None and status.episodes is not None else 0
