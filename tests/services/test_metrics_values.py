"""How the metrics a service publishes read on the wire: counts as JSON integers (not
``12.0``), totals of seconds as numbers, and the learner's Q means filed under ``q.``
beside its losses under ``loss.`` (services/README.md § Metrics)."""

from __future__ import annotations

import json
import logging
import queue
from types import SimpleNamespace

import numpy as np

from services.learner.service import _update_metric
from services.runtime import MetricsReporter, Rejects


def test_counters_travel_as_integers_and_seconds_as_numbers(zenoh_session, run_keys, wait_until):
    got: queue.Queue[bytes] = queue.Queue()
    key = run_keys.metrics("learner", "0")
    sub = zenoh_session.declare_subscriber(key, lambda s: got.put(s.payload.to_bytes()))
    ctx = SimpleNamespace(keys=run_keys, service="learner", instance="0", run_id=run_keys.run_id)
    reporter = MetricsReporter(zenoh_session, ctx, period_s=1.0)
    rejects = Rejects(logging.getLogger("test"), "x")
    rejects.count("ExperienceBatch.rewards")
    counters = {"updates": 12, "episodes": np.int64(3), "waited_for_experience_s": 1.5,
                **rejects.as_counters("rejected_experience")}  # fmt: skip

    def published() -> bytes | None:
        reporter.publish(counters, {"achieved_u": 1.0})  # again until the subscriber is there
        try:
            return got.get(timeout=0.2)
        except queue.Empty:
            return None

    payload = wait_until(published, what="the metrics message")
    sub.undeclare()
    text = payload.decode()
    assert '"updates":12,' in text.replace(" ", "")  # not 12.0
    obj = json.loads(text)["counters"]
    assert obj == {"updates": 12, "episodes": 3, "waited_for_experience_s": 1.5,
                   "rejected_experience.ExperienceBatch.rewards": 1}  # fmt: skip
    assert all(type(obj[k]) is int for k in ("updates", "episodes"))
    assert type(obj["rejected_experience.ExperienceBatch.rewards"]) is int


def test_q_means_are_filed_under_q_and_losses_under_loss():
    update = ("meta_critic_loss", "basic_critic_loss", "actor_loss", "q_mean", "q_mean_2",
              "meta_q_mean")  # fmt: skip
    names = {k: _update_metric(k) for k in update}
    assert names == {
        "meta_critic_loss": "loss.meta_critic_loss", "basic_critic_loss": "loss.basic_critic_loss",
        "actor_loss": "loss.actor_loss", "q_mean": "q.q_mean", "q_mean_2": "q.q_mean_2",
        "meta_q_mean": "q.meta_q_mean",
    }  # fmt: skip
