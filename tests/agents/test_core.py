"""The seams of agents/core.py: every registered policy is a ``Policy``, every learner a
``Learner``, the registry builds them only from their own config, and typed layer lists
keep torch's parameter names (checkpoints and weights messages depend on them)."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from agents.common.layers import LayerList
from agents.common.spec import ObsSpec
from agents.core import Learner, Policy
from agents.ddpg.config import DDPGConfig
from agents.registry import ALGORITHMS, algorithm
from hddpg.errors import ConfigError

IMAGE_FREE = ObsSpec(frame_stack=0, image=False, sensor_dim=6)


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_every_algorithm_builds_a_policy_and_a_learner_that_fit_the_seams(name: str) -> None:
    spec = algorithm(name)
    config = spec.config_cls(batch_size=4)
    policy = spec.make_policy(config, IMAGE_FREE)
    learner = spec.make_learner(config, IMAGE_FREE, device="cpu")
    assert isinstance(policy, Policy)
    assert isinstance(learner, Learner)
    assert spec.name == name == learner.algorithm
    assert policy.n_actors == learner.n_actors == config.n_actors
    policy.load_weights(learner.export_weights())


def test_registry_refuses_another_algorithms_config() -> None:
    with pytest.raises(ConfigError, match=r"hddpg takes a HDDPGConfig, got a DDPGConfig"):
        algorithm("hddpg").make_policy(DDPGConfig(), IMAGE_FREE)
    with pytest.raises(ConfigError, match=r"dqn takes a DQNConfig"):
        algorithm("dqn").make_learner(DDPGConfig(), IMAGE_FREE, device="cpu")


def test_a_wrapper_with_the_methods_is_a_policy() -> None:
    inner = algorithm("ddpg").make_policy(DDPGConfig(), IMAGE_FREE)

    class Recording:
        n_actors = inner.n_actors
        begin_episode = inner.begin_episode
        act = inner.act
        load_weights = inner.load_weights
        set_exploration = inner.set_exploration
        seed = inner.seed

    assert isinstance(Recording(), Policy)
    assert not isinstance(object(), Policy)


def test_layer_list_is_a_module_list_with_the_same_names() -> None:
    torch.manual_seed(0)
    typed = LayerList(nn.Linear(2, 2) for _ in range(3))
    torch.manual_seed(0)
    plain = nn.ModuleList(nn.Linear(2, 2) for _ in range(3))
    assert isinstance(typed, nn.ModuleList)
    assert list(typed.state_dict()) == list(plain.state_dict())
    for a, b in zip(typed.state_dict().values(), plain.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert isinstance(typed[1], nn.Linear)
    assert isinstance(typed[:-1], LayerList) and len(typed[:-1]) == 2
    assert [m.out_features for m in typed] == [2, 2, 2]
