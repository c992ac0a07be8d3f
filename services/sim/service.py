"""The simulator service: one environment acting on the latest weights, streaming
experience to the learner (PROTOCOL.md §Writing your own simulator, done our way).

Per process: one env (``services.sim.make_env``), one policy of the experiment's
algorithm (``agents.registry``), one ``ExperienceRecorder``. Acting follows the thesis:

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
from collections import Counter, deque
from typing import Any

import numpy as np
import torch
import zenoh

from agents.registry import algorithm
from hddpg.errors import HddpgError
from protocol.backpressure import CreditGate
from protocol.codec import encode
from protocol.errors import ProtocolError
from protocol.messages import ExplorationControl, LearnerStatus
from protocol.recorder import ExperienceRecorder
from protocol.streams import declare_alive, declare_publisher, get_latest, has_subscribers
from services.board import Board, sim_scalars
from services.inbox import Latest, WeightsInbox, weights_shapes
from services.runtime import (
    Members,
    MetricsReporter,
    RateMeter,
    Rejects,
    ServiceContext,
    StopSignal,
    close_session,
    decode_or_count,
    derive_seed,
    open_service_session,
)
from services.sim.registry import make_env
from services.sim.stepping import act_and_record

log = logging.getLogger("sim")

RETRY_LATEST_S = 2.0
RETURNS_WINDOW = 20


class SimService:
    def __init__(self, ctx: ServiceContext, stop: StopSignal) -> None:
        self.ctx, self.stop = ctx, stop
        exp = ctx.experiment
        self.settings = exp.sim
        self.sim_id = ctx.instance
        torch.set_num_threads(self.settings.torch_threads)
        self.seed = derive_seed(exp.run.seed, "sim", self.sim_id)
        spec = exp.spec
        self.env = make_env(exp.env.scenario, exp.env.config)
        self.policy = algorithm(exp.agent.algorithm).policy_cls(
            exp.agent.config, spec.obs_spec, device="cpu"
        )
        self.policy.seed(self.seed)
        self.recorder = ExperienceRecorder(self.sim_id, frame_stack=spec.wire_frame_stack)
        self.gate = CreditGate()
        self.gate_lock = threading.Condition()
        self.weights = WeightsInbox(log, exp.limits, weights_shapes(self.policy))
        self.control = Latest()
        self.control_version = 0
        self.rejects = Rejects(log, "message")
        self.steps = 0
        self.episodes = 0
        self.batches = 0
        self.transitions_sent = 0
        self.credit_wait_s = 0.0
        self.events: Counter[str] = Counter()
        self.returns: deque[float] = deque(maxlen=RETURNS_WINDOW)
        self.sigma: tuple[float, ...] = ()
        self.epsilon: float | None = None
        self._steps_meter = RateMeter()
        self._status_behind_since: float | None = None
        self.board = Board.of_service(ctx)
        """TensorBoard files: returns and steps/s at the global episode (services/board.py)."""

    # -- Zenoh callbacks ---------------------------------------------------------------
    def _on_status(self, sample: zenoh.Sample) -> None:
        msg = decode_or_count(sample, LearnerStatus, self.ctx.experiment.limits, self.rejects)
        if msg is None:
            return
        with self.gate_lock:
            self.gate.on_status(msg, alive_sims=max(1, self.members.count()))
            self.gate_lock.notify_all()

    def _on_control(self, sample: zenoh.Sample) -> None:
        limits = self.ctx.experiment.limits
        msg = decode_or_count(sample, ExplorationControl, limits, self.rejects, self._check_control)
        if msg is not None:
            self._offer_control(msg)

    def _check_control(self, msg: ExplorationControl) -> None:
        """σ for every actor (or one for all, or none: no OU noise); else refused here,
        on Zenoh's thread, rather than failing in the policy at the next episode."""
        n = self.policy.n_actors
        if msg.sigma and len(msg.sigma) not in (1, n):
            raise ProtocolError("ExplorationControl.sigma", f"0, 1 or {n} values", len(msg.sigma))

    def _offer_control(self, msg: ExplorationControl) -> None:
        with self.control.cond:
            held = self.control.value.version if self.control.value is not None else 0
            known = max(held, self.control_version)
            self.control.offer(msg, msg.version > known)
        if msg.version < known:
            self.rejects.count("stale", f"control version {msg.version} < newest {known}")

    # -- the loop ----------------------------------------------------------------------
    def run(self) -> int:
        ctx = self.ctx
        keys = ctx.keys
        session = open_service_session(ctx.session, self.stop, log)
        if session is None:
            self.env.close()
            log.info("stopped before its Zenoh session opened")
            return 0
        declared: list[Any] = []
        try:
            self.members = Members(session, f"{keys.prefix}/alive/sim/*")
            declared.append(self.members)
            declared.append(declare_alive(session, keys, "sim", self.sim_id))
            self.publisher = declare_publisher(session, "experience", keys.experience(self.sim_id))
            declared.append(self.publisher)
            declared.append(session.declare_subscriber(keys.status, self._on_status))
            declared.append(session.declare_subscriber(keys.weights, self.weights.on_sample))
            declared.append(session.declare_subscriber(keys.control, self._on_control))
            self.metrics = MetricsReporter(session, ctx, self.settings.metrics_period_s)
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
                self._loop(session)
            self._flush()
            self._publish_metrics()
        finally:
            close_session(session, declared)
            self.env.close()
            self.board.close()
        log.info(
            "stopped after %d steps, %d episodes; %d transitions sent in %d batches",
            self.steps,
            self.episodes,
            self.transitions_sent,
            self.batches,
        )
        return 0

    def _first_weights(self, session: zenoh.Session) -> bool:
        """Wait for the learner's weights (and control) before the first step."""
        keys = self.ctx.keys
        deadline = time.monotonic() + self.settings.weights_timeout_s
        while not self.stop.is_set():
            self.weights.fetch(session, keys.weights_latest, timeout_s=RETRY_LATEST_S)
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
                self._offer_control(msg)
        log.info("acting on weights version %d", self.weights.version)
        return True

    def _loop(self, session: zenoh.Session) -> None:
        obs: Any = None
        ep_return, ep_steps = 0.0, 0
        while not self.stop.is_set():
            if obs is None:
                obs = self._begin_episode()
                ep_return, ep_steps = 0.0, 0
            self._swap_weights(session)
            if not self._wait_for_credit():
                break
            step = act_and_record(
                self.env, self.policy, self.recorder, obs, weights_version=self.weights.version
            )
            self.steps += 1
            ep_steps += 1
            ep_return += step.reward
            if step.info["event"] is not None:
                self.events[step.info["event"]] += 1
            obs = step.obs
            if step.done:
                self.episodes += 1
                self.returns.append(ep_return)
                self.board.scalars(
                    self.global_episode(),
                    {"sim/episode_return": ep_return, "sim/episode_steps": ep_steps},
                )
                obs = None
            if step.done or self.recorder.pending >= self.settings.batch_size:
                self._send()
            if self.metrics.due():
                self._publish_metrics()

    def _begin_episode(self) -> Any:
        control = self.control.take()
        if control is not None:
            try:
                self.policy.set_exploration(sigma=control.sigma or None, epsilon=control.epsilon)
            except HddpgError as e:  # (what _check_control cannot see): keep the last one
                self.rejects.count("ExplorationControl", e)
            else:
                self.control_version = control.version
                self.sigma, self.epsilon = tuple(control.sigma), control.epsilon
        seed = self.seed if self.episodes == 0 else None
        obs, _ = self.env.reset(seed=seed)
        self.policy.begin_episode()
        self.recorder.begin_episode(obs)
        return obs

    def _swap_weights(self, session: zenoh.Session) -> None:
        if self.weights.load_into(self.policy) is not None:
            return
        status = self.gate.status
        if status is None or status.weights_version <= self.weights.version:
            self._status_behind_since = None
            return
        now = time.monotonic()
        if self._status_behind_since is None:
            self._status_behind_since = now
        elif now - self._status_behind_since > 1.0:  # a missed put: repair it with a get
            self._status_behind_since = None
            self.weights.fetch(session, self.ctx.keys.weights_latest, timeout_s=RETRY_LATEST_S)
            self.weights.load_into(self.policy)

    def _wait_for_credit(self) -> bool:
        """Block until this simulator may take one more step (its share of the credit
        covers what it holds plus that step); publish what it holds when that is full."""
        t = time.monotonic()
        with self.gate_lock:
            while not self.stop.is_set():
                if self.gate.allowance > self.recorder.pending:
                    break
                if self.recorder.pending:
                    self.gate_lock.release()
                    try:
                        sent = self._send()
                    finally:
                        self.gate_lock.acquire()
                    if sent:
                        continue
                self.gate_lock.wait(0.1)
                if self.metrics.due():
                    self.gate_lock.release()
                    try:
                        self._publish_metrics()
                    finally:
                        self.gate_lock.acquire()
        self.credit_wait_s += time.monotonic() - t
        return not self.stop.is_set()

    def _send(self) -> bool:
        """Publish what the recorder holds as one batch; whether anything went out.

        While no learner subscribes (it is restarting, or the router is away) nothing is
        put — Zenoh would drop it unseen — and the recorder keeps it: it is bounded by
        this simulator's credit, which stops the stepping when used up or stale.
        """
        if not self.recorder.pending or not has_subscribers(self.publisher):
            return False
        batch = self.recorder.take()
        if batch is None:
            return False
        self.publisher.put(encode(batch, self.ctx.experiment.limits))
        with self.gate_lock:
            self.gate.sent(len(batch))
        self.batches += 1
        self.transitions_sent += len(batch)
        log.debug("sent seq %d: %d transitions", batch.seq, len(batch))
        return True

    def _flush(self) -> None:
        """Send what is held (at shutdown: a bounded overshoot of less than one batch)."""
        with contextlib.suppress(Exception):
            self._send()
        if self.recorder.pending:
            log.warning("%d transitions not sent: no learner subscribed", self.recorder.pending)

    def _publish_metrics(self) -> None:
        counters = {
            "env_steps": self.steps,
            "episodes": self.episodes,
            "batches_sent": self.batches,
            "transitions_sent": self.transitions_sent,
            "credit_wait_s": self.credit_wait_s,
            "weights_rejected": self.weights.rejects.total(),
            "rejected": self.rejects.total(),
            **{f"events.{k}": v for k, v in self.events.items()},
            **self.weights.rejects.as_counters("weights_rejected"),
            **self.rejects.as_counters("rejected"),
        }
        returns = list(self.returns)
        gauges: dict[str, float | None] = {
            "env_steps_per_s": self._steps_meter.rate(self.steps),
            "weights_version": self.weights.version,
            "weights_update_count": self.weights.update_count,
            "weights_checksum": self.weights.checksum,
            "pending_transitions": self.recorder.pending,
            "control_version": self.control_version,
            "return_mean": float(np.mean(returns)) if returns else None,
            "credit": self.gate.allowance,
            "alive_sims": self.members.count(),
            "epsilon": self.epsilon,
            **{f"sigma_{g}": s for g, s in enumerate(self.sigma)},
        }
        self.metrics.publish(counters, gauges)
        self.board.scalars(self.global_episode(), sim_scalars(counters, gauges))

    def global_episode(self) -> int:
        """The run's global episode count, as the learner's latest status says (0 before
        the first status)."""
        status = self.gate.status
        return status.episodes if status is not None and status.episodes is not None else 0
