"""Configs: defaults are the thesis's tables, every value loads from an experiment file."""

from __future__ import annotations

import dataclasses

import pytest

from agents.common.device import select_device
from agents.common.spec import THESIS_ACTION_MAX
from agents.ddpg.config import DDPGConfig
from agents.dqn.config import DQNConfig
from agents.hddpg.config import HDDPGConfig
from agents.multi_ddpg.config import MultiDDPGConfig
from agents.registry import ALGORITHMS, algorithm, load_config
from hddpg.config import from_mapping, to_mapping
from hddpg.errors import ConfigError
from services.sim.units import THESIS_ACTION_MAX as SIM_ACTION_MAX


def test_ddpg_defaults_are_lillicrap_hyper_parameters():
    c = DDPGConfig()
    assert (c.actor_lr, c.critic_lr, c.critic_l2, c.tau, c.gamma) == (1e-4, 1e-3, 1e-2, 1e-3, 0.99)
    assert (c.ou_theta, c.ou_sigma, c.ou_dt) == (0.15, 0.2, 1.0)
    assert (c.critic_hidden, c.actor_hidden, c.critic_action_layer) == ((400, 300), (400, 300), 1)
    assert (c.network, c.sharing, c.sensor_fusion, c.pooling) == (
        "proposed",
        "critic_only",
        True,
        "avg",
    )
    assert (c.l2_style, c.pixel_offset) == ("gradient", 0.0)  # as Lillicrap's TensorFlow


def test_multi_ddpg_defaults_are_table_4_1():
    c = MultiDDPGConfig()
    assert (c.critic_lr, c.gamma, c.actor_lr, c.critic_l2, c.batch_size) == (
        1e-3,
        0.9,
        1e-4,
        0.01,
        64,
    )
    assert (c.ou_sigma, c.max_episodes, c.max_episode_steps, c.tau) == (0.12, 5000, 100, 0.001)
    assert (c.critic_hidden, c.actor_hidden) == ((400, 300), (300, 200))
    assert (c.l2_style, c.pixel_offset) == ("gradient", 0.0)  # thesis-literal until an A/B
    assert c.conv_lr is None  # the conv learns at the critic's lr


def test_hddpg_defaults_are_table_5_1():
    c = HDDPGConfig()
    assert (c.meta_gamma, c.basic_lr, c.basic_gamma) == (0.99, 0.001, 0.9)  # meta_lr: below
    assert (c.actor_lr, c.meta_l2, c.basic_l2, c.batch_size) == (0.0001, 0.01, 0.01, 64)
    assert (c.ou_sigma_init, c.ou_sigma_min, c.epsilon_start, c.epsilon_end) == (
        0.12,
        0.021,
        1,
        0.1,
    )
    assert (c.max_episode_steps, c.max_episodes, c.tau) == (50, 5000, 0.001)
    assert (c.meta_hidden, c.basic_critic_hidden, c.actor_hidden) == (
        (512, 256),
        (300, 300),
        (200, 150),
    )


def test_dqn_defaults_are_the_nature_paper_adapted():
    c = DQNConfig()
    assert (c.lr, c.rmsprop_decay, c.rmsprop_eps, c.gamma, c.batch_size) == (
        2.5e-4,
        0.95,
        0.01,
        0.99,
        32,
    )
    assert (c.hidden, c.loss, c.updates_per_step) == ((512,), "huber", 0.25)


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_every_config_round_trips_through_an_experiment_table(name):
    cls = ALGORITHMS[name].config_cls
    table = to_mapping(cls())
    assert from_mapping(cls, table, where="agent") == cls()
    first = dataclasses.fields(cls)[0].name
    with pytest.raises(ConfigError, match=r"agent\.bogus: unknown key"):
        load_config(name, {"bogus": 1})
    with pytest.raises(ConfigError, match=rf"agent\.{first}"):
        load_config(name, {first: object()})


def test_bad_values_name_the_key():
    with pytest.raises(ConfigError, match="gamma"):
        load_config("multi_ddpg", {"gamma": 1.5})
    with pytest.raises(ConfigError, match="critic_action_layer"):
        load_config("ddpg", {"critic_action_layer": 2})
    with pytest.raises(ConfigError, match="basic_mlpconv_kernel"):
        load_config("hddpg", {"basic_mlpconv_kernel": 5})
    with pytest.raises(ConfigError, match=r"agent\.l2_style"):
        load_config("multi_ddpg", {"l2_style": "adamw"})
    with pytest.raises(ConfigError, match=r"agent\.pixel_offset"):
        load_config("ddpg", {"pixel_offset": 2.0})
    with pytest.raises(ConfigError, match="unknown 'ppo'"):
        algorithm("ppo")


def test_the_registry_names_the_five_algorithms():
    assert set(ALGORITHMS) == {"ddpg", "multi_ddpg", "hddpg", "dqn", "td3"}
    for spec in ALGORITHMS.values():
        assert spec.config_cls().batch_size > 0
        assert isinstance(spec.config_cls().balanced, bool)


def test_agents_speak_the_simulators_thesis_units():
    assert THESIS_ACTION_MAX == SIM_ACTION_MAX


def test_device_selection_falls_back_to_cpu_and_rejects_missing_cuda():
    import torch

    assert select_device(None).type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert select_device("cpu").type == "cpu"
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="CUDA is not available"):
            select_device("cuda")
    with pytest.raises(ConfigError):
        select_device("warp-drive")


def test_hddpg_departs_from_table_5_1_only_where_the_camera_ab_showed_it_must():
    """The defaults that depart (docs/REPRODUCTION.md) and the thesis-literal config."""
    from services.config import load_experiment

    c = HDDPGConfig()
    assert (c.l2_style, c.pixel_offset, c.epsilon_anneal_steps) == ("decoupled", 0.5, 20_000)
    assert c.meta_lr == 0.001  # Table 5-1: 0.0025
    assert c.noise_units == "normalized"  # σ 0.12 of the tanh range, not of thesis units
    assert (c.meta_loss, c.shared_conv_lr) == ("mse", None)  # tried, not adopted
    literal = load_experiment(
        "configs/hddpg_approach_object_table51.toml", resolve_env=False
    ).agent.config
    assert (literal.l2_style, literal.pixel_offset, literal.epsilon_anneal_steps) == (
        "gradient",
        0.0,
        100_000,
    )
    assert (literal.meta_lr, literal.meta_l2, literal.basic_l2) == (0.0025, 0.01, 0.01)
    assert literal.noise_units == "thesis"


@pytest.mark.parametrize(
    "name", ["basic3", "basic3_short", "basic6", "basic6_incompetent", "basic12"]
)
def test_multi_ddpg_with_the_camera_runs_h_ddpgs_conv_fixes(name):
    """Table 4-1 as given kills the last mlpconv perceptron, the two fixes alone conv2
    (docs/REPRODUCTION.md); the code defaults stay Table 4-1, the camera configs depart
    (decoupled L2, centred pixels, a slower conv), one config runs it as given."""
    from services.config import load_experiment

    c = load_experiment(f"configs/multi_ddpg_{name}.toml", resolve_env=False).agent.config
    assert (c.l2_style, c.pixel_offset, c.conv_lr) == ("decoupled", 0.5, 1e-4)
    literal = load_experiment(
        "configs/multi_ddpg_basic3_table41.toml", resolve_env=False
    ).agent.config
    assert (literal.l2_style, literal.pixel_offset, literal.conv_lr) == ("gradient", 0.0, None)
    assert literal.critic_l2 == c.critic_l2 == 0.01
    assert literal.critic_lr == c.critic_lr == 1e-3


def test_only_scenario_3_holds_the_meta_critics_exploratory_choice():
    """Algorithm 5.1 draws ε at every step (meta_explore_hold 1); scenario 3 departs
    (docs/REPRODUCTION.md, the A/B of its h-DDPG section)."""
    from services.config import load_experiment

    def hold(name: str) -> int:
        exp = load_experiment(f"configs/{name}.toml", resolve_env=False)
        return int(exp.agent.config.meta_explore_hold)

    assert HDDPGConfig().meta_explore_hold == 1
    assert hold("hddpg_doorway_escape") == 10
    assert hold("hddpg_approach_object") == hold("hddpg_approach_target") == 1
    assert hold("hddpg_approach_object_table51") == 1
