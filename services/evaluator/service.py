"""The evaluator service: the 10-episode tests of the latest weights, every N global
training episodes (``[evaluator]``), in its own environment, without exploration noise.

It follows ``learner/status`` for the global episode count (``LearnerStatus.episodes``)
and ``weights`` (newest valid version; refused ones counted by reason), and for each due
evaluation publishes the basic and/or compound EvalResult on ``eval/<instance>``,
appends it to ``runs/<run>/eval.jsonl`` (its JSON wire form with this process's
``provenance`` added: commit, versions, machine, config hash, seed), rewrites ``eval.csv``
from it and redraws ``plots/learning_curves.png``. The learner turns each basic result's
per-actor reward per action into σ_g (eq 5.3) for the simulators.

Training continues while a test runs (the thesis paused it; here simulators keep
stepping): each result names the weights version, update count and global episode it
tested. If a test takes longer than N episodes of training, the missed points are
skipped: the next test is at the next multiple of N.
"""

from __future__ import annotations

import json
import logging
import time
from collections import deque
from typing import Any

import zenoh

from agents.common.device import configure_cpu
from agents.common.weights import export_weights
from hddpg.metrics import COUNTER, GAUGE, Figures
from hddpg.provenance import provenance
from protocol.codec import encode
from protocol.messages import EvalResult, LearnerStatus
from protocol.streams import declare_alive, declare_publisher, has_subscribers
from services.board import Board, eval_scalars
from services.evaluator.eval_table import write_eval_csv
from services.evaluator.plots import plot_learning_curves, read_eval_log
from services.evaluator.policies import PolicyKeeper
from services.evaluator.testing import (
    Evaluated,
    StoppedError,
    basic_result,
    basic_test,
    compound_result,
    compound_test,
    episode_seeds,
    return_result,
)
from services.inbox import WEIGHTS_GET_TIMEOUT_S, Latest, WeightsInbox, weights_shapes
from services.runtime import (
    Declared,
    MetricsReporter,
    Rejects,
    Service,
    ServiceContext,
    StopSignal,
    decode_or_count,
)
from services.sim.registry import make_experiment_env

log = logging.getLogger("evaluator")

UNSENT_RESULTS = 16
"""Results kept for publication while nobody subscribes (the oldest go first)."""


def next_target(done: list[dict[str, Any]], every: int, at_start: bool) -> int:
    """The global episode of the next evaluation, after those in ``done`` (eval.jsonl)."""
    if not done:
        return 0 if at_start else every
    last = max(int(r.get("global_episode", 0)) for r in done)
    return (last // every + 1) * every


class EvaluatorService(Service):
    log = log

    def __init__(self, ctx: ServiceContext, stop: StopSignal) -> None:
        super().__init__(ctx, stop)
        exp = ctx.experiment
        self.settings = exp.evaluator
        configure_cpu(self.settings.torch_threads)
        self.env = make_experiment_env(exp)
        self.to_env = exp.spec.action.to_env
        self.policy = exp.agent.make_eval_policy(exp.spec.obs_spec, device="cpu")
        self.weights = WeightsInbox(log, exp.limits, weights_shapes(self.policy))
        self.status = Latest()
        self.rejects = Rejects(log, "message")
        self.target = next_target(
            read_eval_log(ctx.folder.eval_log), self.settings.every_episodes, self.settings.at_start
        )
        self.evaluations = 0
        self._testing = False
        self.test_s = 0.0
        self.last: dict[str, EvalResult] = {}
        self.unsent: deque[bytes] = deque(maxlen=UNSENT_RESULTS)
        """Results (in eval.jsonl already) not yet published: no learner subscribed."""
        self.tasks = [exp.spec.task_names.index(t) for t in exp.basic_tasks()]
        self.provenance = provenance(exp.source, exp.run.seed)
        """Where this evaluator's results come from: in every eval.jsonl line and policy."""
        kind = "return" if exp.test_return else "compound" if exp.test_compound else "basic"
        self.keeper = PolicyKeeper(ctx.folder.policies, kind, provenance=self.provenance)
        self.board = Board.of_service(ctx)
        """TensorBoard files: each test result at its global episode (services/board.py)."""

    def _on_status(self, sample: zenoh.Sample) -> None:
        msg = decode_or_count(sample, LearnerStatus, self.ctx.experiment.limits, self.rejects)
        if msg is not None:
            self.status.offer(msg, True)

    def declare(self, session: zenoh.Session, declared: Declared) -> None:
        keys = self.ctx.keys
        declared.keep(declare_alive(session, keys, "evaluator", self.ctx.instance))
        self.publisher = declared.keep(
            declare_publisher(session, "eval", keys.eval(self.ctx.instance))
        )
        declared.keep(session.declare_subscriber(keys.status, self._on_status))
        declared.keep(session.declare_subscriber(keys.weights, self.weights.on_sample))
        self.metrics = MetricsReporter(session, self.ctx, self.settings.metrics_period_s)

    def loop(self, session: zenoh.Session) -> None:
        log.info(
            "evaluator %s of run %s: next test at global episode %d, every %d, %d episodes",
            self.ctx.instance,
            self.ctx.run_id,
            self.target,
            self.settings.every_episodes,
            self.settings.episodes,
        )
        status: LearnerStatus | None = None
        while not self.stop.is_set():
            status = self.status.take() or status
            episodes = status_episodes(status)
            if episodes is not None and episodes >= self.target:
                self._evaluate(session, episodes)
            else:
                self.stop.wait(0.1)
            self._publish_unsent()
            if self.metrics.due():
                self._publish_metrics()
        self._publish_unsent()
        if self.unsent:
            log.warning("%d results not published (in eval.jsonl): nobody subscribed",
                        len(self.unsent))  # fmt: skip
        self._publish_metrics()

    def release(self) -> None:
        self.env.close()
        self.board.close()

    def farewell(self) -> str:
        return f"stopped after {self.evaluations} evaluations"

    def _evaluate(self, session: zenoh.Session, episodes: int) -> None:
        exp = self.ctx.experiment
        if self.weights.load_into(self.policy) is None and self.weights.version == 0:
            self.weights.fetch(session, self.ctx.keys.weights_latest, WEIGHTS_GET_TIMEOUT_S)
            if self.weights.load_into(self.policy) is None:
                log.info("waiting for weights")
                self.stop.wait(0.5)
                return
        evaluated = Evaluated(
            weights_version=self.weights.version,
            update_count=self.weights.update_count,
            global_episode=episodes,
            scenario=exp.env.scenario,
            evaluator=self.ctx.instance,
        )
        seeds = episode_seeds(exp.run.seed, episodes, self.settings.episodes)
        t = time.monotonic()
        self._testing = True
        results: list[EvalResult] = []
        try:
            env, policy, to_env = self.env, self.policy, self.to_env
            if exp.test_basic:
                per_actor = basic_test(env, policy, self.tasks, seeds, self._poll, to_env=to_env)
                results.append(basic_result(per_actor, exp.basic_tasks(), evaluated))
            if exp.test_compound:
                eps = compound_test(env, policy, seeds, self._poll, to_env=to_env)
                results.append(compound_result(eps, evaluated, exp.env.config.meta_reward))
            if exp.test_return:
                eps = compound_test(env, policy, seeds, self._poll, to_env=to_env)
                results.append(return_result(eps, evaluated))
        except StoppedError:
            return
        finally:
            self._testing = False
        self.test_s = time.monotonic() - t
        for result in results:
            data = encode(result, exp.limits)
            self.unsent.append(data)
            with self.ctx.folder.eval_log.open("ab") as f:
                f.write(eval_line(data, self.provenance))
            self.last[result.kind] = result
            self.board.scalars(result.global_episode, eval_scalars(result, exp.basic_tasks()))
            log.info("%s", describe(result))
            if self.keeper.keep(result, export_weights(self.policy.network)):
                log.info("best %s test so far: policy saved", result.kind)
        self.evaluations += 1
        self.board.flush()
        write_eval_csv(self.ctx.folder.eval_log)  # eval.csv: the same tests, as a table
        every = self.settings.every_episodes
        latest = status_episodes(self.status.value) or episodes
        self.target = (max(episodes, latest) // every + 1) * every  # missed points skipped
        if self.settings.plots:
            plot_learning_curves(
                read_eval_log(self.ctx.folder.eval_log),
                self.ctx.folder.plots / "learning_curves.png",
                title=f"{exp.agent.algorithm} on {exp.env.scenario} (run {self.ctx.run_id})",
            )

    def _publish_unsent(self) -> None:
        """Publish held results once a subscriber (the learner) is there: a result put
        while it restarts, or while the router is away, would be dropped unseen, and
        its p_g would never reach σ_g."""
        while self.unsent and has_subscribers(self.publisher):
            self.publisher.put(self.unsent.popleft())

    def _poll(self) -> bool:
        """Between test steps: keep the metrics flowing; whether to abandon the test."""
        if self.metrics.due():
            self._publish_metrics()
        return self.stop.is_set()

    def _publish_metrics(self) -> None:
        """The evaluator's figures (``hddpg/metrics.py``), on the wire only: its
        TensorBoard files hold the test results themselves, at their global episode."""
        m = Figures()
        m.record("weights_version", self.weights.version, GAUGE)
        m.record("weights_checksum", self.weights.checksum, GAUGE)
        m.record("next_test_episode", self.target, GAUGE)
        m.record("testing", float(self._testing), GAUGE)
        m.record("last_test_s", self.test_s, GAUGE)
        if "compound" in self.last:
            m.record("success_rate", self.last["compound"].success_rate, GAUGE)
            m.record("reward_mean", self.last["compound"].reward_mean, GAUGE)
        if "return" in self.last:
            m.record("reward_mean", self.last["return"].reward_mean, GAUGE)
        if "basic" in self.last:
            for g, p in enumerate(self.last["basic"].actor_reward_per_action):
                m.record(f"reward_per_action_{g}", p, GAUGE)
        m.record("evaluations", self.evaluations, COUNTER)
        m.record("weights_rejected", self.weights.rejects.total(), COUNTER)
        m.record_each(self.weights.rejects.as_counters("weights_rejected"), COUNTER)
        m.record_each(self.rejects.as_counters("rejected"), COUNTER)
        self.metrics.publish(m)


def eval_line(data: bytes, record: dict[str, Any]) -> bytes:
    """One line of eval.jsonl: an EvalResult's JSON wire form with ``provenance`` added
    (the wire message itself stays as PROTOCOL.md has it)."""
    obj = json.loads(data)
    obj["provenance"] = record
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode() + b"\n"


def status_episodes(status: LearnerStatus | None) -> int | None:
    """The global episode count a LearnerStatus carries (None: no status yet)."""
    if status is None:
        return None
    return status.episodes


def describe(result: EvalResult) -> str:
    """One line for logs and ``hddpg watch``."""
    head = f"{result.kind} test @ episode {result.global_episode} (v{result.weights_version})"
    if result.kind == "compound":
        return (
            f"{head}: success {result.success_rate:.0%}, reward {result.reward_mean:.2f} ± "
            f"{result.reward_std:.2f}, steps {result.steps_mean:.1f}"
        )
    if result.kind == "return":
        return (
            f"{head}: return {result.reward_mean:.1f} ± {result.reward_std:.1f}, "
            f"steps {result.steps_mean:.1f}"
        )
    p = ", ".join(f"{v:.2f}" for v in result.actor_reward_per_action)
    return f"{head}: reward per action [{p}]"
