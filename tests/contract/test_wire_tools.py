"""`hddpg protocol show` and `hddpg protocol check` against a live router."""

import threading
import time

import numpy as np
import pytest
from make_golden import golden_messages

from protocol import check, show
from protocol.check import Checker
from protocol.codec import encode, encoding_of
from protocol.keys import Keys
from protocol.messages import ExperienceBatch, Weights
from protocol.recorder import ExperienceRecorder
from protocol.streams import LatchedPublisher, declare_alive, declare_publisher, has_subscribers
from protocol.tap import TapItem

GOLDEN = {type(m).__name__: m for m in golden_messages().values()}


def item(key, msg=None, payload=None, encoding=None):
    return TapItem(time.time(), key, encoding or encoding_of(msg), payload or encode(msg), "put")


def batches(n, sim="sim-0", k=2):
    rec, rng = ExperienceRecorder(sim, k), np.random.default_rng(0)

    def obs():
        return {"image": rng.integers(0, 255, (k, 8, 8), dtype=np.uint8), "sensors": np.zeros(6)}

    rec.begin_episode(obs())
    out = []
    for _ in range(n):
        for _ in range(3):
            rec.record(obs(), action=[0, 0], actor=0, rewards=[0.0], meta_reward=0.0,
                       terminated=False, truncated=False)  # fmt: skip
        out.append(rec.take())
    return out


def test_checker_accepts_a_conforming_stream():
    keys = Keys("exp1")  # the golden Metrics' run
    c = Checker(keys)
    for b in batches(4):
        c.feed(item(keys.experience("sim-0"), b))
    others = {
        "Weights": keys.weights,
        "LearnerStatus": keys.status,
        "Metrics": keys.metrics("sim", "sim-0"),
        "EvalResult": keys.eval("eval-0"),
    }
    for name, key in others.items():
        c.feed(item(key, GOLDEN[name]))
    assert c.ok(("experience", "weights")), c.errors
    assert c.counts["experience"].valid == 4 and c.counts["experience"].lost == 0


@pytest.mark.parametrize(
    ("feed", "error"),
    [
        (lambda k: [item(k.experience("sim-1"), batches(1)[0])], "'sim-1' as in the key"),
        (lambda k: [item(k.experience("sim-0"), b) for b in batches(4)[::2]], "lost before seq 2"),
        (lambda k: [item(k.experience("sim-0"), b) for b in batches(2)[::-1]], "(a repeat)"),
        (
            lambda k: [item(k.weights, Weights(2, 0, {})), item(k.weights, Weights(2, 0, {}))],
            "strictly rising",
        ),
        (lambda k: [item(k.metrics("sim", "other"), GOLDEN["Metrics"])], "as in the key"),
        (lambda k: [item(k.weights_latest, GOLDEN["Weights"])], "answered by queryables"),
        (lambda k: [item(k.status, GOLDEN["Weights"])], "encoding"),
        (
            lambda k: [item(k.weights, payload=b"\x00garbage", encoding=encoding_of(Weights))],
            "Weights",
        ),
        (lambda k: [item(k.prefix + "/nonsense", GOLDEN["Metrics"])], "one of the streams"),
    ],
    ids=[
        "sim-mismatch",
        "gap",
        "repeat",
        "version",
        "metrics-key",
        "latest-put",
        "encoding",
        "garbage",
        "unknown-key",
    ],
)
def test_checker_reports_each_violation(feed, error):
    keys = Keys("run")
    c = Checker(keys)
    for i in feed(keys):
        c.feed(i)
    assert not c.ok()
    assert any(error in e for e in c.errors), c.errors


def test_checker_flags_frames_that_were_never_sent_but_not_frames_sent_before_it_started():
    keys = Keys("run")
    bs = batches(3)
    late = Checker(keys)
    for b in bs[1:]:  # started after batch 0: its frames are unknown, not missing
        late.feed(item(keys.experience("sim-0"), b))
    assert late.ok(), late.errors
    b = bs[2]
    broken = ExperienceBatch(
        **{**vars(b), "stack": b.stack + 100, "next_stack": b.next_stack + 100}
    )
    c = Checker(keys)
    c.feed(item(keys.experience("sim-0"), bs[0]))
    c.feed(item(keys.experience("sim-0"), bs[1]))
    c.feed(item(keys.experience("sim-0"), broken))
    assert any("never sent" in e for e in c.errors), c.errors


class PublishWhenHeard:
    """Puts ``messages`` on ``key`` from a thread once the tool under test subscribes;
    ``join`` fails the test when no subscriber showed up within ``timeout_s`` (it used
    to put them into the void at the deadline and let the test fall through)."""

    def __init__(self, session, stream, key, messages, timeout_s=60.0):
        self.failure = None
        self.thread = threading.Thread(
            target=self._run, args=(session, stream, key, messages, timeout_s), daemon=True
        )
        self.thread.start()

    def _run(self, session, stream, key, messages, timeout_s):
        pub = declare_publisher(session, stream, key)
        deadline = time.monotonic() + timeout_s
        while not has_subscribers(pub):
            if time.monotonic() >= deadline:
                self.failure = f"nobody subscribed to {key} within {timeout_s} s"
                return
            time.sleep(0.005)
        for m in messages:
            pub.put(encode(m))

    def join(self):
        self.thread.join()
        if self.failure is not None:
            pytest.fail(self.failure)


def tool_args(run_keys, endpoint, *extra):
    return ["--run", run_keys.run_id, *extra, "--zenoh-mode", "client", "--zenoh-connect", endpoint]


def test_protocol_check_passes_a_conforming_system(
    zenoh_router, zenoh_session_factory, run_keys, capsys
):
    session = zenoh_session_factory()
    token = declare_alive(session, run_keys, "sim", "sim-0")
    latched = LatchedPublisher(session, run_keys, "weights")
    latched.put(GOLDEN["Weights"])
    t = PublishWhenHeard(session, "experience", run_keys.experience("sim-0"), batches(5))
    # it listens until it has the 5 batches (however slow the machine), at most 120 s
    args = ["--count", "5", "--duration", "120", "--expect", "experience"]
    code = check.main(tool_args(run_keys, zenoh_router, *args, "--expect", "weights_latest"))
    t.join()
    out = capsys.readouterr().out
    assert code == 0, out
    assert "OK" in out and "alive sim/sim-0" in out
    del token


def test_protocol_check_fails_a_broken_system(
    zenoh_router, zenoh_session_factory, run_keys, capsys
):
    session = zenoh_session_factory()
    t = PublishWhenHeard(session, "experience", run_keys.experience("sim-0"), batches(4)[::2])
    code = check.main(tool_args(run_keys, zenoh_router, "--count", "2", "--duration", "120"))
    t.join()
    out = capsys.readouterr().out
    assert code == 1
    assert "lost before seq 2" in out and "FAILED" in out


def test_protocol_check_fails_when_nothing_is_seen(zenoh_router, run_keys, capsys):
    assert check.main(tool_args(run_keys, zenoh_router, "--duration", "0.3")) == 1
    assert "nothing seen" in capsys.readouterr().out


def test_protocol_show_prints_one_decoded_line_per_message(
    zenoh_router, zenoh_session_factory, run_keys, capsys
):
    session = zenoh_session_factory()
    token = declare_alive(session, run_keys, "learner", "0")  # --run RUN: a live run
    msgs = [GOLDEN["LearnerStatus"], GOLDEN["LearnerStatus"]]
    t = PublishWhenHeard(session, "status", run_keys.status, msgs)
    code = show.main(tool_args(run_keys, zenoh_router, "--count", "3", "--duration", "20"))
    t.join()
    del token
    lines = capsys.readouterr().out.strip().splitlines()
    assert code == 0 and len(lines) == 3
    assert sum("alive/learner/0 JOIN" in line for line in lines) == 1  # the run's token
    statuses = [line for line in lines if "learner/status LearnerStatus" in line]
    assert len(statuses) == 2 and all('"insert_limit":2100' in line for line in statuses)


def test_show_describes_bulk_messages_and_invalid_ones():
    keys = Keys("run")
    line = show.describe_item(item(keys.experience("sim-0"), GOLDEN["ExperienceBatch"]))
    assert "experience/sim-0 ExperienceBatch sim=sim-0 seq=7 n=2 frames=4 k=3" in line
    assert "events=crash:1" in line
    line = show.describe_item(item(keys.weights, GOLDEN["Weights"]))
    assert "version=3 update_count=1500 arrays=3 params=10 crc32=0xbf28bebb" in line
    line = show.describe_item(item(keys.weights, payload=b"\x01", encoding=encoding_of(Weights)))
    assert "INVALID" in line and "Weights" in line


def test_latest_metrics_keeps_the_newest_metrics_of_each_instance(
    zenoh_session_factory, run_keys, wait_until
):
    """The benchmark's view of a run: per service instance, the last Metrics heard;
    a payload that is not a Metrics JSON object is skipped, not raised."""
    import json

    from protocol.tap import LatestMetrics

    listener, sender = zenoh_session_factory(), zenoh_session_factory()
    with LatestMetrics(listener, run_keys.all_metrics) as latest:
        key = run_keys.metrics("sim", "0")

        def put(n):
            m = {"service": "sim", "instance": "0", "counters": {"steps": n}}
            sender.put(key, json.dumps(m).encode())

        put(0)
        wait_until(lambda: latest.get("sim/0") or put(0), what="the first metrics")
        sender.put(key, b"not json")
        for n in (1, 2, 3):
            put(n)
        wait_until(lambda: (latest.get("sim/0") or {})["counters"]["steps"] == 3, what="n = 3")
        assert set(latest.latest) == {"sim/0"} and latest.get("learner/0") is None
