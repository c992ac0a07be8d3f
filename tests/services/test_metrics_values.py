"""How the metrics a service publishes read on the wire: counts as JSON integers (not
``12.0``), totals of seconds as numbers, and each figure in the place its declared family
gives it — in the Metrics message and in TensorBoard alike (services/README.md § Metrics,
hddpg/metrics.py)."""

from __future__ import annotations

import json
import logging
import queue
from types import SimpleNamespace

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from hddpg.metrics import COUNTER, EXPLORATION, GAUGE, HEALTH, LOSS, Figures, Q
from runstore.folder import RunFolder
from services.board import Board
from services.runtime import MetricsReporter, Rejects


def published_once(zenoh_session, run_keys, wait_until, figures: Figures) -> str:
    """The Metrics JSON text a real reporter puts for ``figures``, read off Zenoh."""
    got: queue.Queue[bytes] = queue.Queue()
    key = run_keys.metrics("learner", "0")
    sub = zenoh_session.declare_subscriber(key, lambda s: got.put(s.payload.to_bytes()))
    ctx = SimpleNamespace(keys=run_keys, service="learner", instance="0", run_id=run_keys.run_id)
    reporter = MetricsReporter(zenoh_session, ctx, period_s=1.0)

    def published() -> bytes | None:
        reporter.publish(figures)  # again until the subscriber is there
        try:
            return got.get(timeout=0.2)
        except queue.Empty:
            return None

    payload = wait_until(published, what="the metrics message")
    sub.undeclare()
    return payload.decode()


def test_counters_travel_as_integers_and_seconds_as_numbers(zenoh_session, run_keys, wait_until):
    rejects = Rejects(logging.getLogger("test"), "x")
    rejects.count("ExperienceBatch.rewards")
    m = Figures()
    m.record("updates", 12, COUNTER)
    m.record("episodes", np.int64(3), COUNTER)
    m.record("waited_for_experience_s", 1.5, COUNTER)
    m.record_each(rejects.as_counters("rejected_experience"), COUNTER)
    m.record("achieved_u", 1.0, GAUGE)
    text = published_once(zenoh_session, run_keys, wait_until, m)
    assert '"updates":12,' in text.replace(" ", "")  # not 12.0
    obj = json.loads(text)["counters"]
    assert obj == {"updates": 12, "episodes": 3, "waited_for_experience_s": 1.5,
                   "rejected_experience.ExperienceBatch.rewards": 1}  # fmt: skip
    assert all(type(obj[k]) is int for k in ("updates", "episodes"))
    assert type(obj["rejected_experience.ExperienceBatch.rewards"]) is int


def test_a_figure_recorded_in_one_line_reaches_the_message_and_tensorboard_by_its_family(
    zenoh_session, run_keys, wait_until, tmp_path
):
    """No list to edit and no name to guess from: a new counter, a new gauge and a Q mean
    whose name says nothing of Q each land where their family says, on both writers."""
    m = Figures()
    m.record("frames_dropped", 7, COUNTER)  # a counter no reader has heard of
    m.record("queue_ms", 2.5, GAUGE)
    m.record("sigma_1", 0.25, EXPLORATION)
    m.record("critic_loss", 0.125, LOSS)
    m.record("value_estimate", -1.5, Q)  # no "q_mean" in the name
    m.record("alive.fc1", 0.75, HEALTH)
    m.record("weights_checksum", 99.0, GAUGE, board=False)
    msg = json.loads(published_once(zenoh_session, run_keys, wait_until, m))
    assert msg["counters"] == {"frames_dropped": 7}
    assert msg["gauges"] == {
        "queue_ms": 2.5, "sigma_1": 0.25, "loss.critic_loss": 0.125, "q.value_estimate": -1.5,
        "health.alive.fc1": 0.75, "weights_checksum": 99.0,
    }  # fmt: skip

    folder = RunFolder(tmp_path, "r1")
    board = Board(folder, "learner")
    board.figures(40, m)
    board.close()
    acc = EventAccumulator(str(folder.path / "tb" / "learner"))
    acc.Reload()
    got = {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}
    assert got == {
        "learner/frames_dropped": [(40, 7.0)], "learner/queue_ms": [(40, 2.5)],
        "exploration/sigma_1": [(40, 0.25)], "loss/critic_loss": [(40, 0.125)],
        "q/value_estimate": [(40, -1.5)], "health/alive.fc1": [(40, 0.75)],
    }  # fmt: skip


def test_a_second_record_of_a_name_replaces_the_first_in_its_place_and_keeps_its_family():
    m = Figures()
    m.record("reward_mean", 1.0, GAUGE)
    m.record("testing", 0.0, GAUGE)
    m.record("reward_mean", 2.0, GAUGE)
    assert list(m.gauges().items()) == [("reward_mean", 2.0), ("testing", 0.0)]
    with pytest.raises(ValueError, match="'testing' recorded as loss, already a gauge"):
        m.record("testing", 1.0, LOSS)
