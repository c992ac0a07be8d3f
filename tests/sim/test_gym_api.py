"""The Gymnasium face of the simulator: registration, checkers, spaces, options, errors."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import scenarios.catalogue
import scenarios.config
import services.sim
import services.sim.registry
from hddpg.config import from_mapping
from hddpg.errors import ConfigError
from services.sim import SCENARIOS, EnvConfig, env_id, make_env

IDS = [f"hddpg/P3AT-{name}-v0" for name in SCENARIOS]


def test_importing_the_package_registers_six_ids_without_loading_pybullet():
    code = (
        "import sys, gymnasium as gym, services.sim\n"
        f"assert all(i in gym.registry for i in {IDS!r})\n"
        "assert 'pybullet' not in sys.modules\n"
        "from services.sim.units import thesis_to_env; thesis_to_env([1, 1])\n"
        "assert 'pybullet' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    assert sorted(IDS) == sorted(
        [
            "hddpg/P3AT-Basic3-v0",
            "hddpg/P3AT-Basic6-v0",
            "hddpg/P3AT-Basic12-v0",
            "hddpg/P3AT-ApproachObject-v0",
            "hddpg/P3AT-ApproachTarget-v0",
            "hddpg/P3AT-DoorwayEscape-v0",
        ]
    )


@pytest.mark.parametrize(
    ("scenario", "image"),
    [(name, True) for name in SCENARIOS] + [("Basic12", False), ("DoorwayEscape", False)],
)
def test_env_passes_the_gymnasium_and_sb3_checkers(scenario, image):
    env = gym.make(env_id(scenario), image=image, render_mode="rgb_array").unwrapped
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a checker warning is a failure too
            gymnasium_check_env(env)
            sb3_check_env(env, warn=True)
    finally:
        env.close()


def test_gym_make_passes_keyword_options_to_the_env():
    env = gym.make("hddpg/P3AT-Basic3-v0", task="left", frame_stack=4, punishment=-1.0)
    try:
        u = env.unwrapped
        assert (u.task, u.frame_stack, u.config.punishment) == ("left", 4, -1.0)
        obs, _ = env.reset(seed=0)
        assert obs["image"].shape == (4, 64, 64)
    finally:
        env.close()


@pytest.mark.parametrize(
    ("scenario", "frames", "steps"), [("Basic6", 3, 100), ("ApproachTarget", 4, 50)]
)
def test_defaults_follow_the_thesis_chapters(scenario, frames, steps):
    env = make_env(scenario)
    try:
        assert env.frame_stack == frames  # §3/§4: 3 frames; §5.5: 4 frames
        assert env.max_steps == steps  # Table 4-1: 100; Table 5-1: 50
        space = env.observation_space
        assert space["image"] == gym.spaces.Box(0, 255, (frames, 64, 64), np.uint8)
        assert space["sensors"].shape == (6,)
        assert space["sensors"].low.tolist() == [0, 0, 0, 0, -5, -5]
        assert space["sensors"].high.tolist() == [10, 10, 10, 10, 5, 5]
        assert env.action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    finally:
        env.close()


def test_image_free_variant_observes_only_the_sensors():
    env = make_env("ApproachObject", image=False)
    try:
        obs, _ = env.reset(seed=0)
        assert set(obs) == {"sensors"} == set(env.observation_space.spaces)
        obs, *_ = env.step(env.action_space.sample())
        assert set(obs) == {"sensors"}
    finally:
        env.close()


def test_make_env_takes_a_config_loaded_from_a_toml_table():
    config = from_mapping(EnvConfig, {"frame_stack": 2, "meta_reward": 20}, where="env")
    env = make_env("hddpg/P3AT-ApproachObject-v0", config, image=False)
    try:
        assert env.unwrapped.config == EnvConfig(frame_stack=2, meta_reward=20.0, image=False)
        assert env.unwrapped.scenario == "ApproachObject"
    finally:
        env.close()


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: make_env("Basic3", bogus=1), "env.bogus: unknown key"),
        (lambda: make_env("Basic3", frame_stack=0), "frame_stack"),
        (lambda: make_env("Basic3", image="yes"), "env.image: expected true or false"),
        (lambda: make_env("Basic12", task="straight"), "task: expected one of forward_fast"),
        (lambda: make_env("DoorwayEscape", task="forward"), "take no task"),
        (lambda: make_env("Maze"), "scenario: expected one of Basic3"),
        (lambda: make_env("Basic3", render_mode="human"), "render_mode"),
    ],
)
def test_bad_settings_raise_a_config_error_naming_the_key(call, message):
    with pytest.raises(ConfigError, match=message):
        call()


def test_frames_are_stacked_oldest_first(drive):
    env = make_env("Basic3", frame_stack=3)
    try:
        obs, _ = env.reset(options={"pose": (0.0, 0.0, 0.0)})
        assert all(np.array_equal(obs["image"][0], f) for f in obs["image"])  # reset: k copies
        frames = [obs["image"][-1]]
        for _ in range(3):
            obs, *_ = env.step(np.array([-0.4, 0.4], dtype=np.float32))  # turn: the view changes
            frames.append(obs["image"][-1])
        assert np.array_equal(obs["image"], np.stack(frames[-3:]))
        assert not np.array_equal(frames[-1], frames[-2])
    finally:
        env.close()


def test_observations_are_copies_not_views_of_the_env_buffers():
    env = make_env("Basic3")
    try:
        first, _ = env.reset(seed=1)
        kept = first["image"].copy()
        env.step(np.array([-0.4, 0.4], dtype=np.float32))
        assert np.array_equal(first["image"], kept)
    finally:
        env.close()


def test_render_is_a_top_down_rgb_view_that_shows_the_robot_move():
    env = make_env("ApproachObject", image=False, render_mode="rgb_array")
    try:
        env.reset(options={"pose": (-1.0, -1.0, 0.0)})
        a = env.render()
        env.reset(options={"pose": (1.0, 1.0, 0.0)})
        b = env.render()
        assert np.array_equal(env.render(mode="rgb_array"), b)
    finally:
        env.close()
    assert a.shape == (320, 320, 3) and a.dtype == np.uint8
    changed = np.any(a != b, axis=2)
    assert 100 < changed.sum() < 0.2 * changed.size  # the robot, not the whole scene


def test_ground_truth_is_the_pose_the_info_reports():
    env = make_env("ApproachTarget", image=False)
    try:
        env.reset(seed=2)
        *_, info = env.step(np.array([0.3, 0.3], dtype=np.float32))
        truth = env.unwrapped.ground_truth()
        assert [truth.pose.x_m, truth.pose.y_m, truth.pose.yaw_rad] == info["pose"].tolist()
        assert truth.layout.decoy is not None and truth.steps == 1
    finally:
        env.close()


def test_every_step_info_has_the_contract_keys():
    env = make_env("Basic6", image=False)
    try:
        env.reset(seed=0)
        *_, info = env.step(env.action_space.sample())
    finally:
        env.close()
    assert {"event", "speed", "yaw_rate", "rewards", "meta_reward"} <= set(info)
    assert info["rewards"].dtype == np.float32 and info["rewards"].shape == (6,)
    assert info["meta_reward"] == 0.0


def test_the_package_exports_the_catalogue_config_and_factory_it_documents():
    assert sorted(services.sim.__all__) == [
        "COMPOUND_SCENARIOS", "EnvConfig", "SCENARIOS", "env_id", "make_env", "register_envs",
        "scenario_name",
    ]  # fmt: skip
    # each name is the one its home module defines, not a copy that could drift from it
    assert services.sim.EnvConfig is scenarios.config.EnvConfig
    assert services.sim.make_env is services.sim.registry.make_env
    assert services.sim.SCENARIOS == scenarios.catalogue.SCENARIOS
    assert set(services.sim.COMPOUND_SCENARIOS) < set(services.sim.SCENARIOS)
    assert services.sim.env_id("Basic3") == "hddpg/P3AT-Basic3-v0"
    assert services.sim.scenario_name("basic3") == "Basic3"
    env = services.sim.make_env("DoorwayEscape", services.sim.EnvConfig(image=False, max_steps=7))
    try:
        assert env.unwrapped.max_steps == 7 and env.unwrapped.config.image is False
    finally:
        env.close()
