"""The network-health detector (agents/common/health.py) on layers killed on purpose."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents.common import health, health_report
from agents.common.spec import ObsSpec
from agents.hddpg.config import HDDPGConfig
from agents.hddpg.learning import HDDPGLearner

SPEC = ObsSpec(frame_stack=4, image=True, sensor_dim=6)


@pytest.fixture
def probe(make_batch):
    return make_batch(SPEC, 4, 64, np.random.default_rng(0))


def fresh_learner() -> HDDPGLearner:
    return HDDPGLearner(HDDPGConfig(), SPEC, device="cpu")


def test_layer_activity_counts_units_never_positive_as_dead():
    x = torch.tensor([[1.0, -1.0, 0.0], [2.0, -3.0, 0.5]])  # unit 1 never positive
    a = health.layer_activity(x)
    assert a.units == 3 and a.alive == pytest.approx(2 / 3)
    assert a.active == pytest.approx(3 / 6)


def test_a_fresh_h_ddpg_learner_reports_every_relu_layer_alive(probe):
    values = fresh_learner().health(probe)
    names = {k[6:] for k in values if k.startswith("alive.")}
    assert names == {
        "conv1", "conv2", "conv3", "mlpconv", "mlpconv_p1", "mlpconv_p2",
        "meta_fc1", "meta_fc2", "basic_fc1", "basic_fc2",
    }  # fmt: skip
    assert all(values[f"alive.{n}"] > 0.3 for n in names)
    assert not [w for w in health.warnings(values) if "dead" in w]
    assert [values[f"actor_{g}.saturated"] for g in range(4)] == [0.0] * 4


def test_the_basic_critics_per_task_heads_have_no_choice_figures(probe):
    """Head g of the basic critic values actor g's own task (eq 4.1): the heads are not
    alternatives one of which is chosen, so no greedy choice, gap or churn is written for
    them (the meta critic's columns are, and have them)."""
    values = fresh_learner().health(probe)
    basic = {k for k in values if k.startswith("basic_q.")}
    assert basic == {"basic_q.q_spread", "basic_q.q_abs_mean"}
    assert {"meta_q.advantage_spread", "meta_q.action_gap", "meta_q.choice_0"} <= set(values)
    # its blindness is judged on the Q spread, as per-task heads are
    assert "basic_q.q_spread" in health_report.blindness_figures(values)


def test_killing_the_meta_critics_first_layer_is_reported(probe):
    learner = fresh_learner()
    with torch.no_grad():
        learner.networks.acting.meta_critic.layers[0].bias.fill_(-1e3)
    values = learner.health(probe)
    assert values["alive.meta_fc1"] == 0.0
    assert "meta_fc1 dead (0% of units alive)" in health.warnings(values)
    # nothing reaches the output: the meta Q is the same in every state, and says so
    assert values["meta_q.advantage_spread"] < health.BLIND_BELOW
    assert any(w.startswith("meta_q blind") for w in health.warnings(values))


def test_killing_a_shared_conv_layer_is_reported(probe):
    learner = fresh_learner()
    with torch.no_grad():
        learner.networks.acting.shared_conv.layers[0].bias.fill_(-1e3)
    warnings = health.warnings(learner.health(probe))
    assert "conv1 dead (0% of units alive)" in warnings
    assert not any(w.startswith("conv3") for w in warnings)  # constant, but not dead


def test_a_meta_critic_that_sees_the_state_is_not_blind(probe):
    learner = fresh_learner()
    with torch.no_grad():
        torch.nn.init.normal_(learner.networks.acting.meta_critic.layers[-1].weight, std=1.0)
    values = learner.health(probe)
    assert values["meta_q.advantage_spread"] > 10 * health.BLIND_BELOW
    assert sum(values[f"meta_q.choice_{g}"] for g in range(4)) == pytest.approx(1.0)


def test_the_norms_of_an_update_separate_the_td_and_l2_gradients(probe):
    learner = fresh_learner()
    learner.health(probe)  # asks the next update to measure
    learner.update(probe)
    values = learner.health(probe)
    meta_l2 = learner.config.meta_l2
    assert values["meta_critic.grad_l2_norm"] == pytest.approx(
        meta_l2 * values["meta_critic.weight_norm"], rel=1e-6
    )
    assert values["meta_critic.grad_td_norm"] > 0
    assert "meta_critic.l2_over_td.acting.meta_critic.layers.0" in values


BASIC3 = ObsSpec(frame_stack=3, image=True, sensor_dim=6)


def test_multi_ddpg_health_names_its_mlpconv_stack_and_critic(make_batch):
    from agents.multi_ddpg.config import MultiDDPGConfig
    from agents.multi_ddpg.learning import MultiDDPGLearner

    learner = MultiDDPGLearner(MultiDDPGConfig(), BASIC3, device="cpu")
    probe = make_batch(BASIC3, 3, 64, np.random.default_rng(0))
    values = learner.health(probe)
    names = {k[6:] for k in values if k.startswith("alive.")}
    assert names == {
        "conv1", "conv1_p1", "conv1_p2", "conv2", "conv3", "conv3_p1", "conv3_p2",
        "critic_fc1", "critic_fc2",
    }  # fmt: skip
    assert not [w for w in health.warnings(values) if "dead" in w]
    # per-task heads: a spread across states, no choice between them
    assert values["critic_q.q_spread"] > 0 and "critic_q.advantage_spread" not in values
    assert [values[f"actor_{g}.saturated"] for g in range(3)] == [0.0, 0.0, 0.0]
    line = health.summary(values)
    assert line is not None and "critic_fc2" in line and "critic_q spread" in line
    assert line.endswith("actors at bound 0%/0%/0%")
    with torch.no_grad():
        learner.networks.acting.trunk.convs.layers[1].bias.fill_(-1e3)
        learner.networks.critic.layers[1].bias.fill_(-1e3)  # where the action enters
    values = learner.health(probe)
    warnings = health.warnings(values)
    assert "conv2 dead (0% of units alive)" in warnings
    assert "critic_fc2 dead (0% of units alive)" in warnings
    assert values["critic_q.q_spread"] < 1e-6  # nothing of the state reaches Q
    assert any(w.startswith("critic_q blind") for w in warnings)


@pytest.mark.parametrize("sharing", ["critic_only", "none"])
def test_ddpg_health_shows_an_actor_pinned_at_the_bound(make_batch, sharing):
    from agents.ddpg.config import DDPGConfig
    from agents.ddpg.learning import DDPGLearner

    learner = DDPGLearner(DDPGConfig(sharing=sharing), BASIC3, device="cpu")
    probe = make_batch(BASIC3, 3, 64, np.random.default_rng(0))
    values = learner.health(probe)
    convs = {"conv1", "conv2", "conv3", "conv3_p1", "conv3_p2"}
    expected = {f"actor_{c}" for c in convs} | {f"critic_{c}" for c in convs}
    names = {k[6:] for k in values if k.startswith("alive.")}
    assert names == (expected if sharing == "none" else convs) | {
        "actor_fc1", "actor_fc2", "critic_fc1", "critic_fc2",
    }  # fmt: skip
    assert values["actor.saturated"] == 0.0
    assert not [w for w in health.warnings(values) if "dead" in w]
    with torch.no_grad():
        learner.networks.acting.actor.layers[-1].bias.fill_(10.0)  # tanh(10) = 1 − 4e-9
    assert learner.health(probe)["actor.saturated"] == 1.0


def test_dqn_health_reports_its_layers_and_its_choice_between_the_fixed_skills(make_batch):
    from agents.dqn.config import DQNConfig
    from agents.dqn.learning import DQNLearner

    learner = DQNLearner(DQNConfig(), SPEC, device="cpu")
    probe = make_batch(SPEC, 4, 64, np.random.default_rng(0))
    values = learner.health(probe)
    names = {k[6:] for k in values if k.startswith("alive.")}
    assert {"conv1", "conv2", "conv3", "q_fc1"} <= names
    assert sum(values[f"q.choice_{g}"] for g in range(4)) == pytest.approx(1.0)
    assert "q.advantage_spread" in values
    assert " | q spread " in (health.summary(values) or "")
    with torch.no_grad():
        learner.networks.acting.q.layers[0].bias.fill_(-1e3)
    values = learner.health(probe)
    assert "q_fc1 dead (0% of units alive)" in health.warnings(values)
    assert any(w.startswith("q blind") for w in health.warnings(values))


def test_q_health_measures_the_action_gap_q_magnitude_and_churn_by_hand():
    q = torch.tensor([[1.0, 3.0, 2.5], [-4.0, 0.0, -1.0]])  # greedy 1 (gap 0.5), 1 (gap 1.0)
    h = health.q_health(q, alternatives=True)
    assert h.action_gap == pytest.approx(0.75)
    assert h.q_abs_mean == pytest.approx((1 + 3 + 2.5 + 4 + 0 + 1) / 6)
    assert h.churn is None and h.greedy.tolist() == [1, 1]
    later = health.q_health(
        torch.tensor([[1.0, 3.0, 2.5], [0.0, -1.0, 2.0]]),
        alternatives=True,
        previous_greedy=h.greedy,
    )
    assert later.churn == pytest.approx(0.5)  # state 2's greedy choice moved from 1 to 2
    per_task = health.q_health(q, alternatives=False)
    assert per_task.action_gap is None and per_task.churn is None


def test_the_meta_critics_churn_is_measured_between_health_measurements(probe, make_batch):
    learner = fresh_learner()
    first = learner.health(probe)
    assert "meta_q.churn" not in first  # nothing to compare with yet
    assert first["meta_q.action_gap"] >= 0.0 and first["meta_q.q_abs_mean"] > 0.0
    assert learner.health(probe)["meta_q.churn"] == 0.0  # same weights, same choices
    with torch.no_grad():  # make actor 3 the greedy choice in every state
        learner.networks.acting.meta_critic.layers[-1].bias.copy_(torch.tensor([0, 0, 0, 1e3]))
    moved = learner.health(probe)
    assert moved["meta_q.churn"] == pytest.approx(1.0 - first["meta_q.choice_3"])
    assert moved["meta_q.choice_3"] == 1.0 and moved["meta_q.action_gap"] > 900
