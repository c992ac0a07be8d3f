"""Owner: how L2 enters (gradient vs decoupled), per-parameter learning rates, norms."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from agents.common.layers import image_to_float
from agents.common.optim import Owner


def layer() -> nn.Linear:
    torch.manual_seed(0)
    return nn.Linear(3, 2)


def test_decoupled_l2_shrinks_weights_by_lr_times_l2_beside_adam():
    lin = layer()
    w0, b0 = lin.weight.detach().clone(), lin.bias.detach().clone()
    owner = Owner("o", list(lin.named_parameters()), 0.01, l2=0.5, l2_style="decoupled")
    loss = 0.0 * lin(torch.ones(1, 3)).sum()  # zero TD gradient: only the decay moves W
    owner.step(loss)
    torch.testing.assert_close(lin.weight.detach(), w0 * (1 - 0.01 * 0.5))
    torch.testing.assert_close(lin.bias.detach(), b0)  # biases are not decayed


def test_gradient_l2_under_adam_moves_every_weight_by_about_one_learning_rate():
    """Why the thesis-literal L2 kills layers: Adam normalises l2·W to ±lr per step."""
    lin = layer()
    w0 = lin.weight.detach().clone()
    owner = Owner("o", list(lin.named_parameters()), 0.01, l2=0.5, l2_style="gradient")
    owner.step(0.0 * lin(torch.ones(1, 3)).sum())
    torch.testing.assert_close((w0 - lin.weight.detach()).abs(), torch.full_like(w0, 0.01))


def test_named_parameters_can_have_their_own_learning_rate():
    lin = layer()
    owner = Owner("o", list(lin.named_parameters()), 0.01, lrs={"weight": 0.001})
    assert sorted(g["lr"] for g in owner.optimizer.param_groups) == [0.001, 0.01]
    w0, b0 = lin.weight.detach().clone(), lin.bias.detach().clone()
    owner.step(lin(torch.ones(1, 3)).sum())
    assert (w0 - lin.weight.detach()).abs().max().item() == pytest.approx(0.001, rel=1e-4)
    assert (b0 - lin.bias.detach()).abs().max().item() == pytest.approx(0.01, rel=1e-4)


def test_pixel_offset_centres_the_image():
    image = torch.tensor([0, 255], dtype=torch.uint8).view(1, 1, 1, 2)
    assert image_to_float(image).flatten().tolist() == [0.0, 1.0]
    assert image_to_float(image, 0.5).flatten().tolist() == [-0.5, 0.5]


@pytest.mark.parametrize("name", ["ddpg", "multi_ddpg"])
def test_the_camera_fixes_of_h_ddpg_reach_every_actor_critic(name):
    """l2_style and pixel_offset are settings of DDPG and multi-DDPG too: the trunk sees
    centred pixels and every optimiser shrinks its weights beside Adam."""
    from agents.common.spec import ObsSpec
    from agents.registry import algorithm, load_config

    spec = ObsSpec(frame_stack=3, image=True, sensor_dim=6)
    config = load_config(name, {"l2_style": "decoupled", "pixel_offset": 0.5})
    learner = algorithm(name).learner_cls(config, spec, device="cpu")
    assert {o.l2_style for o in learner.owners.values()} == {"decoupled"}
    trunk = learner.networks.acting.trunk
    image = torch.full((1, 3, 64, 64), 255, dtype=torch.uint8)
    sensors = torch.zeros(1, 6)
    centred = trunk(image, sensors)
    trunk.pixel_offset = 0.0
    assert not torch.equal(centred, trunk(image, sensors))
