"""Simulator-side back-pressure: the fleet shares the learner's credit."""

from protocol.backpressure import CreditGate
from protocol.messages import LearnerStatus


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def status(inserted, limit, updates=0):
    return LearnerStatus(updates, inserted, limit, inserted, True, 1)


def test_no_status_no_sending():
    assert not CreditGate().may_send()


def test_each_simulator_gets_its_share_of_the_credit():
    gate = CreditGate(now=Clock())
    gate.on_status(status(inserted=1000, limit=1100), alive_sims=3)
    assert gate.allowance == 34  # ceil(100 / 3)
    gate.sent(32)
    assert gate.may_send() and gate.allowance == 2
    gate.sent(32)
    assert not gate.may_send()


def test_a_new_status_renews_the_share():
    gate = CreditGate(now=Clock())
    gate.on_status(status(0, 64), alive_sims=1)
    gate.sent(64)
    assert not gate.may_send()
    gate.on_status(status(64, 96, updates=32), alive_sims=1)
    assert gate.allowance == 32


def test_a_learner_that_is_ahead_grants_nothing():
    gate = CreditGate(now=Clock())
    gate.on_status(status(inserted=500, limit=400))
    assert gate.allowance == 0


def test_a_stale_status_closes_the_gate():
    clock = Clock()
    gate = CreditGate(stale_after_s=5.0, now=clock)
    gate.on_status(status(0, 1000))
    clock.t = 4.9
    assert gate.may_send()
    clock.t = 5.1
    assert not gate.may_send()


def test_fleet_overshoot_is_bounded_by_one_batch_per_simulator():
    sims, batch, credit = 7, 32, 1000
    gates = [CreditGate(now=Clock()) for _ in range(sims)]
    for g in gates:
        g.on_status(status(0, credit), alive_sims=sims)
    sent = 0
    for g in gates:
        while g.may_send():
            g.sent(batch)
            sent += batch
    assert credit <= sent < credit + sims * batch
