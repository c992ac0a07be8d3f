"""The protocol over real Zenoh sessions on loopback (router + clients, multicast off)."""

import queue
import threading
import time

import numpy as np
import pytest
import zenoh
from make_golden import golden_messages
from wire_testing import assert_same_message

from protocol import codec
from protocol.messages import ExplorationControl, Weights
from protocol.streams import (
    STREAMS,
    LatchedPublisher,
    declare_alive,
    declare_publisher,
    decode_sample,
    get_latest,
    has_subscribers,
)

GOLDEN = {type(m).__name__: m for m in golden_messages().values()}
PUBLISHED = {  # stream -> (golden example, key of the run)
    "experience": ("ExperienceBatch", lambda k: k.experience("sim-0")),
    "weights": ("Weights", lambda k: k.weights),
    "status": ("LearnerStatus", lambda k: k.status),
    "control": ("ExplorationControl", lambda k: k.control),
    "eval": ("EvalResult", lambda k: k.eval("eval-0")),
    "metrics": ("Metrics", lambda k: k.metrics("sim", "sim-0")),
}


class Inbox:
    """A subscriber whose callback only enqueues (never blocks a Zenoh thread)."""

    def __init__(self, session, key_expr, liveliness=False):
        self.items: queue.Queue = queue.Queue()
        if liveliness:
            self.sub = session.liveliness().declare_subscriber(
                key_expr, self.items.put, history=True
            )
        else:
            self.sub = session.declare_subscriber(key_expr, self.items.put)

    def get(self, timeout_s=10.0):
        return self.items.get(timeout=timeout_s)


def experience_publishers(session_factory, keys, wait_until, n):
    """n simulator sessions, each with its experience publisher, heard by a subscriber."""
    pubs = [
        declare_publisher(session_factory(), "experience", keys.experience(f"sim-{i}"))
        for i in range(n)
    ]
    for p in pubs:
        wait_until(lambda p=p: has_subscribers(p), what="the experience subscription")
    return pubs


@pytest.mark.parametrize("stream", sorted(PUBLISHED))
def test_put_reaches_a_subscriber_with_the_streams_encoding_and_qos(
    stream, zenoh_session_factory, run_keys, wait_until
):
    name, key_of = PUBLISHED[stream]
    publisher_session, subscriber_session = zenoh_session_factory(), zenoh_session_factory()
    inbox = Inbox(subscriber_session, run_keys.everything)
    pub = declare_publisher(publisher_session, stream, key_of(run_keys))
    wait_until(lambda: has_subscribers(pub), what="the subscription to reach the publisher")
    pub.put(codec.encode(GOLDEN[name]))
    sample = inbox.get()
    assert str(sample.key_expr) == key_of(run_keys)
    assert str(sample.encoding) == codec.encoding_of(GOLDEN[name])
    spec = STREAMS[stream]
    assert (sample.congestion_control, sample.priority, sample.express) == (
        spec.congestion_control,
        spec.priority,
        spec.express,
    )
    assert_same_message(decode_sample(sample), GOLDEN[name])


def test_a_late_process_gets_the_latest_weights_and_control_by_query(
    zenoh_session_factory, run_keys
):
    learner, late = zenoh_session_factory(), zenoh_session_factory()
    weights_pub = LatchedPublisher(learner, run_keys, "weights")
    control_pub = LatchedPublisher(learner, run_keys, "control")
    assert get_latest(late, run_keys.weights_latest, Weights, timeout_s=2) is None  # nothing yet
    for version in (1, 2, 3):
        weights_pub.put(Weights(version, version * 100, {"w": np.full((3, 2), version)}))
    control_pub.put(GOLDEN["ExplorationControl"])
    got = get_latest(late, run_keys.weights_latest, Weights)
    assert got is not None and got.version == 3 and got.update_count == 300
    assert np.array_equal(got.arrays["w"], np.full((3, 2), 3, np.float32))
    assert (
        get_latest(late, run_keys.control_latest, ExplorationControl)
        == GOLDEN["ExplorationControl"]
    )


@pytest.mark.timeout(120)
def test_a_20_megabyte_weights_message_round_trips_by_put_and_by_get(
    zenoh_session_factory, run_keys, wait_until
):
    """Zenoh fragments and reassembles 20 MB with its default limits, both ways.

    The put goes through a BLOCK publisher: the weights stream itself is DROP, and on a
    loaded machine a 20 MB DROP put may be dropped whole — as PROTOCOL.md says, which is
    why ``weights/latest`` exists; that reply path is the second half of this test.
    """
    learner, sim = zenoh_session_factory(), zenoh_session_factory()
    arrays = {
        f"layer{i}.weight": np.random.default_rng(i).standard_normal((1250, 1000)) for i in range(4)
    }
    weights = Weights(9, 9000, arrays, time_s=time.time())
    data = codec.encode(weights)
    assert len(data) > 20_000_000
    inbox = Inbox(sim, run_keys.weights)
    pub = learner.declare_publisher(
        run_keys.weights,
        encoding=codec.encoding_of(Weights),
        congestion_control=zenoh.CongestionControl.BLOCK,
    )
    wait_until(lambda: has_subscribers(pub), what="the weights subscription")
    pub.put(data)
    by_put = decode_sample(inbox.get(timeout_s=60))
    latched = LatchedPublisher(learner, run_keys, "weights")
    latched.put(weights)
    by_get = get_latest(sim, run_keys.weights_latest, Weights, timeout_s=60)
    for got in (by_put, by_get):
        assert got.checksum == weights.checksum and got.n_params == 5_000_000
        assert_same_message(got, weights)


def test_liveliness_join_and_leave_are_seen_by_a_subscriber(zenoh_session_factory, run_keys):
    watcher, service = zenoh_session_factory(), zenoh_session_factory()
    already = declare_alive(service, run_keys, "learner", "0")
    inbox = Inbox(watcher, run_keys.all_alive, liveliness=True)
    first = inbox.get()  # history: the token that existed before the subscription
    assert (str(first.key_expr), first.kind) == (
        run_keys.alive("learner", "0"),
        zenoh.SampleKind.PUT,
    )
    token = declare_alive(service, run_keys, "sim", "sim-7")
    joined = inbox.get()
    assert (str(joined.key_expr), joined.kind) == (
        run_keys.alive("sim", "sim-7"),
        zenoh.SampleKind.PUT,
    )
    token.undeclare()
    left = inbox.get()
    assert (str(left.key_expr), left.kind) == (
        run_keys.alive("sim", "sim-7"),
        zenoh.SampleKind.DELETE,
    )
    service.close()  # a closing session takes its remaining tokens with it
    gone = inbox.get()
    assert (str(gone.key_expr), gone.kind) == (
        run_keys.alive("learner", "0"),
        zenoh.SampleKind.DELETE,
    )
    del already


def test_clients_talk_only_through_the_router(
    zenoh_router, zenoh_session_factory, run_keys, wait_until
):
    a, b = zenoh_session_factory("client"), zenoh_session_factory("client")
    assert a.info.routers_zid() and not a.info.peers_zid()
    inbox = Inbox(b, run_keys.status)
    pub = declare_publisher(a, "status", run_keys.status)
    wait_until(lambda: has_subscribers(pub), what="the status subscription")
    pub.put(codec.encode(GOLDEN["LearnerStatus"]))
    assert decode_sample(inbox.get()) == GOLDEN["LearnerStatus"]


def test_a_peer_and_a_client_meet_through_the_router(zenoh_session_factory, run_keys, wait_until):
    peer, client = zenoh_session_factory("peer"), zenoh_session_factory("client")
    inbox = Inbox(client, run_keys.all_metrics)
    pub = declare_publisher(peer, "metrics", run_keys.metrics("sim", "sim-0"))
    wait_until(lambda: has_subscribers(pub), what="the metrics subscription")
    pub.put(codec.encode(GOLDEN["Metrics"]))
    assert decode_sample(inbox.get()) == GOLDEN["Metrics"]


def test_two_runs_on_one_router_do_not_see_each_other(zenoh_session_factory, wait_until):
    from protocol.keys import Keys

    run_a, run_b = Keys("run-a"), Keys("run-b")
    publisher, watcher = zenoh_session_factory(), zenoh_session_factory()
    inbox_a = Inbox(watcher, run_a.everything)
    pub_a = declare_publisher(publisher, "experience", run_a.experience("sim-0"))
    pub_b = declare_publisher(publisher, "experience", run_b.experience("sim-0"))
    wait_until(lambda: has_subscribers(pub_a), what="run a's subscription")
    assert not has_subscribers(pub_b)  # nobody subscribes to run b
    data = codec.encode(GOLDEN["ExperienceBatch"])
    pub_b.put(data)  # same session, link and priority as the next put: it would come first
    pub_a.put(data)
    sample = inbox_a.get()
    assert str(sample.key_expr) == run_a.experience("sim-0")
    assert inbox_a.items.empty()


def test_many_batches_from_concurrent_publishers_arrive_complete_and_in_order(
    zenoh_session_factory, run_keys, wait_until
):
    from protocol.reassembly import Reassembler
    from protocol.recorder import ExperienceRecorder

    learner = zenoh_session_factory()
    inbox = Inbox(learner, run_keys.all_experience)
    pubs = experience_publishers(zenoh_session_factory, run_keys, wait_until, 3)

    def run_sim(i, pub):
        rec, rng = ExperienceRecorder(f"sim-{i}", 4), np.random.default_rng(i)

        def obs():
            return {"image": rng.integers(0, 255, (4, 64, 64), np.uint8), "sensors": np.zeros(6)}

        rec.begin_episode(obs())
        for _ in range(200):
            rec.record(obs(), action=[0, 0], actor=0, rewards=[0.0], meta_reward=0.0,
                       terminated=False, truncated=False)  # fmt: skip
            if rec.pending == 8:
                pub.put(codec.encode(rec.take()))

    threads = [threading.Thread(target=run_sim, args=(i, p)) for i, p in enumerate(pubs)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    reasm = Reassembler(2000)
    for _ in range(3 * 25):
        reasm.ingest(decode_sample(inbox.get()))
    assert reasm.stats.transitions == 3 * 200
    assert reasm.stats.lost_messages == 0 and reasm.stats.missing_frame_transitions == 0


def test_block_back_pressure_loses_nothing_when_the_subscriber_is_slower(
    zenoh_session_factory, run_keys, wait_until
):
    """A learner slower than its sims holds them back (BLOCK); nothing is dropped."""
    learner = zenoh_session_factory()
    sub = learner.declare_subscriber(run_keys.all_experience, zenoh.handlers.FifoChannel(4))
    pubs = experience_publishers(zenoh_session_factory, run_keys, wait_until, 3)
    payload = bytes(200_000)

    def flood(i, pub):
        for seq in range(40):
            pub.put(payload, attachment=f"{i}:{seq}")

    threads = [threading.Thread(target=flood, args=(i, p)) for i, p in enumerate(pubs)]
    for t in threads:
        t.start()
    seen = {i: [] for i in range(3)}
    for _ in range(3 * 40):
        sample = sub.recv()
        time.sleep(0.002)  # a slow consumer: the queues fill and the puts must wait
        i, seq = map(int, sample.attachment.to_bytes().decode().split(":"))
        seen[i].append(seq)
    for t in threads:
        t.join()
    assert all(seqs == list(range(40)) for seqs in seen.values())
