"""The learner service over real Zenoh, driven by a hand-written simulator in the test:
credit, rate, weights versions, refused messages by reason, sequence gaps, σ from test
results (eq 5.3), final checkpoint and a resume with the same counters."""

from __future__ import annotations

import numpy as np
import pytest
from service_testing import Inbox, ServiceThread, make_context
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from agents.hddpg.exploration import ou_sigma
from protocol.codec import encode
from protocol.messages import EvalResult, ExplorationControl, LearnerStatus, Metrics, Weights
from protocol.recorder import ExperienceRecorder
from protocol.streams import declare_publisher, get_latest, has_subscribers
from runstore.checkpoint import load_newest
from services.learner.service import LearnerService


class FakeSim:
    """Sends synthetic 10-step episodes within the learner's credit, like a simulator."""

    def __init__(self, session, keys, name="fake", wait_until=None):
        self.keys, self.wait_until = keys, wait_until
        self.pub = declare_publisher(session, "experience", keys.experience(name))
        self.rec = ExperienceRecorder(name, frame_stack=0)
        self.rng = np.random.default_rng(0)
        self.rec.begin_episode({"sensors": self.rng.random(6)})
        self.sent = 0

    def batch(self, n=8, *, actors=4, rewards=4, weights_version=0):
        for _ in range(n):
            end = self.rec.step == 9
            self.rec.record(
                {"sensors": self.rng.random(6)},
                action=self.rng.uniform(-5, 5, 2),
                actor=int(self.rng.integers(actors)),
                rewards=self.rng.random(rewards),
                meta_reward=-0.01,
                terminated=False,
                truncated=end,
                weights_version=weights_version,
            )
            if end:
                self.rec.begin_episode({"sensors": self.rng.random(6)})
        return self.rec.take()

    def send(self, msg):
        self.pub.put(encode(msg))
        self.sent += len(msg)


@pytest.fixture
def learner(smoke, run_keys, tmp_path, zenoh_router):
    ctx = make_context(smoke, "learner", "0", keys=run_keys, root=tmp_path, router=zenoh_router)
    svc = ServiceThread(lambda stop: LearnerService(ctx, stop))
    yield ctx, svc
    if svc.thread.is_alive():
        svc.stop()


def test_learner_learns_at_u_within_credit_and_counts_what_it_refuses(
    learner, zenoh_session, run_keys, wait_until
):
    ctx, svc = learner
    keys, session = run_keys, zenoh_session
    status, weights = Inbox(session, keys.status), Inbox(session, keys.weights)
    metrics, control = Inbox(session, keys.all_metrics), Inbox(session, keys.control)
    first = wait_until(
        lambda: get_latest(session, keys.weights_latest, Weights, timeout_s=1.0),
        what="weights/latest answered",
    )
    assert (first.version, first.update_count) == (1, 0)
    sim = FakeSim(session, keys, wait_until=wait_until)
    wait_until(lambda: has_subscribers(sim.pub), what="learner subscribed")

    # credit before any update: min_replay + slack (64 + 32)
    s0 = status.get(where=lambda m: isinstance(m, LearnerStatus))
    assert s0.insert_limit - s0.transitions_inserted == 64 + 32 and not s0.ready

    def feed_until(done):
        while not done():
            st = status.get()
            credit = st.insert_limit - sim.sent
            while credit >= 8:
                sim.send(sim.batch(8))
                credit -= 8

    feed_until(lambda: svc.service.core.update_count >= 200)
    core = svc.service.core
    wait_until(lambda: core.rate.may_update() is False, what="learner caught up")
    assert core.transitions_inserted == sim.sent
    assert sim.sent <= core.insert_limit  # never more than the credit
    assert core.rate.achieved == pytest.approx(1.0, rel=0.10)
    versions = [w.version for w in weights.drain() if isinstance(w, Weights)]
    assert versions == sorted(versions) and len(set(versions)) == len(versions)
    assert versions[-1] >= 1 + 200 // 5  # every K = 5 updates

    # a report covering no new transitions, so the next one's lag is of the batch below;
    # drained first: a report from before the feed (no transitions yet) would match too,
    # and the next report's window would then hold the feed's batches
    metrics.drain()
    metrics.get(where=lambda x: isinstance(x, Metrics) and "updates_per_s" in x.gauges
                and x.gauges.get("policy_lag_versions_mean") is None)  # fmt: skip
    # refused: garbage, a wrong reward width, a sim id that is not the key's; then a gap
    # (the refused batch never reached replay: its number is part of the gap)
    sim.pub.put(b"\x93not msgpack")
    sim.send(sim.batch(8, actors=3, rewards=3))
    other = FakeSim(session, keys, name="other")
    other.rec.sim = "impostor"
    wait_until(lambda: has_subscribers(other.pub), what="learner subscribed")
    other.pub.put(encode(other.batch(8)))
    sim.rec.next_seq += 2  # two batches "lost", after the refused one
    acted_on = core.weights_version - 3  # acted on weights 3 versions old
    sim.send(sim.batch(8, weights_version=acted_on))
    m = metrics.get(
        where=lambda x: (
            isinstance(x, Metrics)
            and x.counters.get("lost_messages") == 3
            and x.counters.get("rejected_experience", 0) >= 3
        )
    )
    rejected = {k: v for k, v in m.counters.items() if k.startswith("rejected_experience.")}
    assert rejected == {
        "rejected_experience.ExperienceBatch": 1,  # not a msgpack map
        "rejected_experience.ExperienceBatch.rewards": 1,  # 3 rewards, the run has 4 tasks
        "rejected_experience.ExperienceBatch.sim": 1,  # not the key's simulator
    }
    assert m.gauges["achieved_u"] == pytest.approx(1.0, rel=0.10)
    # policy lag: the learner's version when the batch came, less the one that acted
    assert m.gauges["policy_lag_versions_mean"] == m.gauges["policy_lag_versions_max"] == 3
    lag_updates = core.learner.update_count - core._update_of_version[acted_on]
    assert 0 < m.gauges["policy_lag_updates_max"] <= lag_updates

    # a basic test result sets σ_g by eq 5.3 for the simulators
    eval_pub = declare_publisher(session, "eval", keys.eval("t"))
    wait_until(lambda: has_subscribers(eval_pub), what="learner subscribed to eval")
    p = (0.9, 0.5, 0.1, -0.2)
    eval_pub.put(
        encode(EvalResult("basic", 10, 3, 100, 40, 0.3, 0.1, 10.0, actor_reward_per_action=p))
    )
    ctl = control.get(
        where=lambda c: isinstance(c, ExplorationControl) and c.eval_global_episode == 40
    )
    assert ctl.sigma == pytest.approx(tuple(ou_sigma(p, 0.12, 0.021)))
    assert 0.1 <= ctl.epsilon < 1.0  # annealed in environment steps

    # stop: the final checkpoint holds the last published version and the counters
    svc.stop()
    ckpt = load_newest(ctx.folder.checkpoints)
    assert ckpt.state["clean"] and ckpt.replay is not None
    assert ckpt.state["learner"]["update_count"] == core.update_count
    assert ckpt.state["weights_version"] == core.weights_version
    assert ckpt.state["weights_update_count"] == core.update_count

    # its TensorBoard file holds the final Metrics message, every counter and gauge under
    # its family's tag, none dropped for want of a list entry, none filed by a guess
    final = metrics.get(
        where=lambda x: (
            isinstance(x, Metrics) and x.counters["checkpoints"] == svc.service.checkpoints_written
        )
    )
    acc = EventAccumulator(str(ctx.folder.path / "tb" / "learner"))
    acc.Reload()
    last = {t: acc.Scalars(t)[-1] for t in acc.Tags()["scalars"] if not t.startswith("health/")}
    wire = {**final.counters, **final.gauges}
    assert set(last) <= {readme_tag(name) for name in wire}, sorted(last)
    for name, value in wire.items():
        if value is not None and not name.startswith("health."):
            point = last[readme_tag(name)]
            assert (point.step, point.value) == (core.update_count, pytest.approx(value)), name
    assert last["learner/lost_messages"].value == 3
    assert last["learner/rejected_experience.ExperienceBatch.rewards"].value == 1
    assert {"loss/meta_critic_loss", "q/meta_q_mean", "exploration/sigma_0"} <= set(last)


def readme_tag(wire_name: str) -> str:
    """The TensorBoard tag services/README.md gives a learner's metric (by its wire name)."""
    family, _, rest = wire_name.partition(".")
    if family in ("loss", "q"):
        return f"{family}/{rest}"
    if wire_name == "epsilon" or wire_name.startswith("sigma_"):
        return f"exploration/{wire_name}"
    return f"learner/{wire_name}"


def test_a_restarted_learner_resumes_with_the_checkpointed_counters(  # noqa: PLR0917
    smoke, run_keys, tmp_path, zenoh_router, zenoh_session, wait_until
):
    keys, session = run_keys, zenoh_session
    ctx = make_context(smoke, "learner", "0", keys=keys, root=tmp_path, router=zenoh_router)
    svc = ServiceThread(lambda stop: LearnerService(ctx, stop))
    wait_until(lambda: get_latest(session, keys.weights_latest, Weights, timeout_s=1.0))
    sim = FakeSim(session, keys)
    wait_until(lambda: has_subscribers(sim.pub))
    for _ in range(12):  # 96 transitions: the whole first credit
        sim.send(sim.batch(8))
    core = svc.service.core
    wait_until(lambda: core.update_count >= 30, what="updates")
    wait_until(lambda: not core.rate.may_update(), what="learner caught up")
    svc.stop()
    before = load_newest(ctx.folder.checkpoints).state

    again = ServiceThread(lambda stop: LearnerService(ctx, stop))
    status = Inbox(session, keys.status)
    w = wait_until(lambda: get_latest(session, keys.weights_latest, Weights, timeout_s=1.0))
    assert (w.version, w.update_count) == (
        before["weights_version"],
        before["learner"]["update_count"],
    )
    st = status.get(where=lambda m: isinstance(m, LearnerStatus))
    assert st.update_count == before["learner"]["update_count"]
    assert st.weights_version == before["weights_version"]
    assert st.episodes == before["episodes"] and st.transitions_inserted == 96
    assert st.replay_size == 96  # replay was checkpointed too (smoke config)
    again.stop()
