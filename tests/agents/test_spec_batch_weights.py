"""Observation spec, batch validation and the named-weights export/load contract."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents.common.batch import BatchError
from agents.common.layers import image_to_float
from agents.common.spec import ObservationError, ObsSpec
from agents.common.weights import WeightsError
from agents.registry import ALGORITHMS
from hddpg.errors import ConfigError, HddpgError

IMAGE = ObsSpec(frame_stack=4, image=True)
SENSORS = ObsSpec(frame_stack=4, image=False)


def obs_for(spec: ObsSpec, rng: np.random.Generator) -> dict[str, np.ndarray]:
    obs = {"sensors": rng.uniform(0, 5, 6).astype(np.float32)}
    if spec.image:
        obs["image"] = rng.integers(0, 256, (spec.frame_stack, 64, 64), dtype=np.uint8)
    return obs


@pytest.mark.parametrize(
    ("obs", "message"),
    [
        ({"sensors": np.zeros(6, np.float32)}, "missing key 'image'"),
        ({"image": np.zeros((4, 64, 64), np.uint8)}, "missing key 'sensors'"),
        ({"image": np.zeros((3, 64, 64), np.uint8), "sensors": np.zeros(6)}, "observation.image"),
        ({"image": np.zeros((4, 64, 64), np.float32), "sensors": np.zeros(6)}, "uint8"),
        ({"image": np.zeros((4, 64, 64), np.uint8), "sensors": np.zeros(5)}, "sensors"),
        ({"image": np.zeros((4, 64, 64), np.uint8), "sensors": np.full(6, np.nan)}, "finite"),
    ],
)
def test_bad_observation_raises_observation_error_naming_the_field(obs, message):
    with pytest.raises(ObservationError, match=message):
        IMAGE.check(obs)


def test_obs_spec_rejects_impossible_specs():
    with pytest.raises(ConfigError):
        ObsSpec(frame_stack=0, image=True)
    with pytest.raises(ConfigError):
        ObsSpec(frame_stack=4, image=False, sensor_dim=0)


def test_images_are_scaled_to_unit_interval_once_inside_the_network():
    image = torch.tensor([0, 128, 255], dtype=torch.uint8).repeat(1, 4, 64, 22)[..., :64]
    x = image_to_float(image)
    assert x.dtype == torch.float32
    assert x.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(x, image.float() / 255.0)
    assert float(x.max()) == pytest.approx(1.0) and float(x.min()) == 0.0


def test_batch_check_names_the_wrong_field(make_batch):
    rng = np.random.default_rng(0)
    batch = make_batch(IMAGE, 3, 8, rng)
    batch.check(IMAGE, action_dim=2, n_rewards=3)
    with pytest.raises(BatchError, match=r"batch\.rewards"):
        batch.check(IMAGE, action_dim=2, n_rewards=4)
    bad = type(batch)(**{**batch.__dict__, "image": batch.image.astype(np.float32)})
    with pytest.raises(BatchError, match=r"batch\.image: expected uint8"):
        bad.check(IMAGE, action_dim=2, n_rewards=3)
    bad = type(batch)(**{**batch.__dict__, "terminated": batch.terminated.astype(np.int64)})
    with pytest.raises(BatchError, match=r"batch\.terminated"):
        bad.check(IMAGE, action_dim=2, n_rewards=3)
    assert issubclass(BatchError, HddpgError)


@pytest.mark.parametrize("spec", [IMAGE, SENSORS], ids=["image", "sensors"])
@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_exported_weights_loaded_into_a_policy_give_identical_actions(name, spec, make_batch):
    algo = ALGORITHMS[name]
    config = algo.config_cls(batch_size=8)
    learner = algo.learner_cls(config, spec, device="cpu")
    rng = np.random.default_rng(1)
    for _ in range(2):  # weights differ from init (TD3 moves its actor every second update)
        learner.update(make_batch(spec, config.n_actors, 8, rng))
    weights = learner.export_weights()
    assert all(a.dtype == np.float32 and a.flags.c_contiguous for a in weights.values())

    policy = algo.policy_cls(config, spec)
    fresh = algo.policy_cls(config, spec)
    policy.load_weights(weights)
    obs = obs_for(spec, rng)
    for actor in range(config.n_actors):
        got = policy.act(obs, explore=False, actor=actor)
        # the learner's own acting network gives the same action
        expected = reference_action(name, learner, spec, obs, actor)
        np.testing.assert_allclose(got.action, expected, rtol=1e-5, atol=1e-6)
        assert got.actor == actor
    if name != "dqn":  # DQN's forced actions are the fixed skills whatever the weights
        differs = any(
            not np.allclose(
                policy.act(obs, explore=False, actor=g).action,
                fresh.act(obs, explore=False, actor=g).action,
            )
            for g in range(config.n_actors)
        )
        assert differs, "loading weights must change the policy"


def reference_action(name, learner, spec, obs, actor) -> np.ndarray:
    image = torch.from_numpy(obs["image"])[None] if spec.image else None
    sensors = torch.from_numpy(obs["sensors"])[None]
    a = learner.networks.acting
    cfg = learner.config
    with torch.no_grad():
        if name in ("ddpg", "td3"):  # TD3 acts with DDPG's acting network
            return a(image, sensors)[0].numpy() * cfg.action_max
        if name == "multi_ddpg":
            return a(actor, image, sensors)[0].numpy() * cfg.action_max
        if name == "hddpg":
            features = a.basic_features(a.shared_maps(image), sensors)
            return a.action(actor, features)[0].numpy() * cfg.action_max
    from agents.dqn.config import FIXED_ACTIONS

    return FIXED_ACTIONS[actor]


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_load_weights_rejects_wrong_names_shapes_and_dtypes_leaving_weights_untouched(name):
    algo = ALGORITHMS[name]
    config = algo.config_cls()
    policy = algo.policy_cls(config, IMAGE)
    good = algo.learner_cls(config, IMAGE, device="cpu").export_weights()
    before = {k: v.clone() for k, v in policy.network.state_dict().items()}
    first = next(iter(good))
    cases = {
        "missing": {k: v for k, v in good.items() if k != first},
        "unexpected": {**good, "extra.weight": np.zeros(3, np.float32)},
        "expected shape": {**good, first: np.zeros((*good[first].shape, 1), np.float32)},
        "expected float32": {**good, first: good[first].astype(np.float64)},
        "NaN": {**good, first: np.full_like(good[first], np.nan)},
    }
    # a wrong array late in the dict must not leave the early ones half-copied
    last = list(good)[-1]
    cases["late wrong shape"] = {**good, last: np.zeros(1, np.float32)}
    for message, arrays in cases.items():
        with pytest.raises(WeightsError, match=message.split()[-1] if " " in message else message):
            policy.load_weights(arrays)
        for k, v in policy.network.state_dict().items():
            assert torch.equal(v, before[k]), f"{message}: {k} changed"
    policy.load_weights(good)
