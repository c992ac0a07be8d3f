"""The rate limiter keeps updates per inserted transition at U once replay is warm, and
its credit holds fast simulators back (Reverb-style sample-to-insert ratio)."""

from __future__ import annotations

import numpy as np
import pytest

from services.learner.rate_limiter import RateLimiter


def run_fleet(u: float, *, sims: int, batch: int, learner_speed: float, steps: int, seed=0):
    """Simulators that send a batch whenever their credit share allows, a learner that
    manages ``learner_speed`` updates per tick when allowed; credit from the limiter."""
    rate = RateLimiter(u, min_size=200, slack=32)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        credit = max(0, rate.insert_limit - rate.inserts)
        share = -(-credit // sims)
        for _ in range(sims):
            if share >= batch or (share > 0 and rng.random() < 0.5):
                rate.inserted(min(batch, share))
        budget = rng.poisson(learner_speed)
        while budget and rate.may_update():
            rate.updated()
            budget -= 1
    return rate


@pytest.mark.parametrize("u", [1.0, 0.25, 4.0])
@pytest.mark.parametrize("learner_speed", [1.0, 20.0, 200.0])
def test_achieved_u_stays_within_ten_percent_whoever_is_faster(u, learner_speed):
    rate = run_fleet(u, sims=3, batch=8, learner_speed=learner_speed, steps=3000)
    assert rate.inserts - rate.min_size > 500  # the run got well past warm-up
    assert rate.achieved == pytest.approx(u, rel=0.10)


def test_no_update_before_replay_holds_its_minimum():
    rate = RateLimiter(1.0, min_size=100, slack=10)
    rate.inserted(100)
    assert not rate.may_update()
    rate.inserted(1)
    assert rate.may_update()
    rate.updated()
    assert not rate.may_update()
    assert rate.achieved == 1.0


def test_credit_grows_with_updates_only():
    rate = RateLimiter(0.5, min_size=100, slack=10)
    assert rate.insert_limit == 110
    rate.inserted(110)
    assert rate.insert_limit == 110  # simulators are held back until the learner learns
    for _ in range(5):
        assert rate.may_update()
        rate.updated()
    assert not rate.may_update()
    assert rate.insert_limit == 120  # 5 updates at U = 0.5 buy 10 more transitions


def test_learner_waits_when_simulators_are_slow():
    rate = RateLimiter(1.0, min_size=10, slack=5)
    rate.inserted(20)
    done = 0
    while rate.may_update():
        rate.updated()
        done += 1
    assert done == 10 and rate.updates == 10


def test_state_round_trips():
    rate = RateLimiter(1.0, min_size=10)
    rate.inserted(50)
    rate.updated(7)
    other = RateLimiter(1.0, min_size=10)
    other.load_state(rate.state())
    assert (other.inserts, other.updates, other.insert_limit) == (50, 7, rate.insert_limit)


def test_nonsense_settings_are_refused():
    with pytest.raises(ValueError, match="updates_per_insert"):
        RateLimiter(0.0)
    with pytest.raises(ValueError, match="min_size"):
        RateLimiter(1.0, min_size=-1)
