"""A simulator over real Zenoh with a real env and policy, the test playing the learner:
it waits for weights and credit, sends exactly its credit, acts on new versions, refuses
bad and stale weights, applies σ and ε, and leaves cleanly."""

from __future__ import annotations

import numpy as np
from service_testing import Inbox, ServiceThread, make_context

from agents.registry import algorithm
from protocol.codec import encode
from protocol.messages import ExperienceBatch, ExplorationControl, LearnerStatus, Metrics, Weights
from protocol.streams import LatchedPublisher, declare_publisher, has_subscribers
from services.runtime import Members
from services.sim.service import SimService


def status(inserted: int, limit: int, version: int) -> bytes:
    return encode(LearnerStatus(0, inserted, limit, inserted, True, version))


def sim_metrics(inbox: Inbox, **want) -> Metrics:
    """The next sim Metrics whose counters/gauges have the wanted values."""

    def ok(m) -> bool:
        if not isinstance(m, Metrics):
            return False
        values = {**m.counters, **m.gauges}
        return all(values.get(k) == v for k, v in want.items())

    return inbox.get(timeout_s=30.0, where=ok)


def test_simulator_acts_on_weights_within_credit_and_refuses_bad_weights(  # noqa: PLR0917
    smoke, run_keys, tmp_path, zenoh_router, zenoh_session, wait_until
):
    keys, session = run_keys, zenoh_session
    spec = algorithm("hddpg")
    learner = spec.learner_cls(smoke.agent.config, smoke.spec.obs_spec, device="cpu")
    arrays = learner.export_weights()
    weights = LatchedPublisher(session, keys, "weights")
    control = LatchedPublisher(session, keys, "control")
    status_pub = declare_publisher(session, "status", keys.status)
    experience, metrics = Inbox(session, keys.all_experience), Inbox(session, keys.all_metrics)
    weights.put(Weights(1, 0, arrays))

    members = Members(session, f"{keys.prefix}/alive/sim/*")
    ctx = make_context(smoke, "sim", "s0", keys=keys, root=tmp_path, router=zenoh_router)
    sim = ServiceThread(lambda stop: SimService(ctx, stop))
    try:
        wait_until(lambda: members.names() == ["s0"], what="the sim's liveliness token")
        # weights (from weights/latest) but no status yet: no step
        sim_metrics(metrics, weights_version=1.0, env_steps=0.0)
        wait_until(lambda: has_subscribers(status_pub), what="sim subscribed to status")
        status_pub.put(status(0, 20, 1))
        got = []
        while sum(map(len, got)) < 20:
            got.append(experience.get(where=lambda m: isinstance(m, ExperienceBatch)))
        assert sum(map(len, got)) == 20  # exactly its credit
        assert [b.seq for b in got] == list(range(len(got)))
        assert all((b.weights_version == 1).all() for b in got)
        # and then it waits: its next reports, made from inside its wait for credit,
        # all still say 20 steps and 20 sent, and no batch comes
        waiting = [sim_metrics(metrics, env_steps=20.0)]
        while len(waiting) < 4:
            waiting.append(metrics.get(timeout_s=30.0, where=lambda m: isinstance(m, Metrics)))
        assert [(m.counters["env_steps"], m.counters["transitions_sent"]) for m in waiting] == [
            (20, 20)
        ] * 4
        assert all(m.gauges["pending_transitions"] == 0 for m in waiting[1:])
        assert not [b for b in experience.drain() if isinstance(b, ExperienceBatch)]

        # a new version is swapped in between steps; the next credit acts on it
        weights.put(Weights(2, 10, {k: a * 0.5 for k, a in arrays.items()}))
        weights.put(Weights(1, 0, arrays))  # stale: refused at once
        sim_metrics(metrics, **{"weights_rejected.stale": 1.0})
        status_pub.put(status(20, 40, 2))
        more = []
        while sum(map(len, more)) < 20:
            more.append(experience.get(where=lambda m: isinstance(m, ExperienceBatch)))
        versions = np.concatenate([b.weights_version for b in more])
        assert versions[-1] == 2 and (np.diff(versions) >= 0).all()

        # wrong arrays: refused, the policy keeps version 2
        bad = dict(arrays)
        bad.pop(next(iter(bad)))
        weights.put(Weights(3, 20, bad))
        ctl = ExplorationControl(version=5, sigma=(0.05, 0.06, 0.07, 0.08), epsilon=0.3)
        control.put(ctl)
        status_pub.put(status(40, 80, 3))
        m = sim_metrics(metrics, **{"weights_rejected.arrays": 1.0, "sigma_3": 0.08})
        assert m.gauges["weights_version"] == 2.0
        assert m.gauges["epsilon"] == 0.3 and m.gauges["control_version"] == 5.0
        assert m.counters["episodes"] >= 4  # 10-step episodes
    finally:
        sim.stop()
    wait_until(lambda: members.count() == 0 and members.left == 1, what="the token gone")
