"""Network shapes and parameter counts (§3.5, §4.4, §5.5, Fig 3.2, Fig 4.2)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from agents import params
from agents.common.layers import ActionCritic, GroupedMlp, conv_out_size, global_pool
from agents.common.spec import ObsSpec
from agents.ddpg.config import DDPGConfig
from agents.ddpg.networks import DDPGNetworks, make_trunk
from agents.hddpg.config import HDDPGConfig
from agents.hddpg.networks import HDDPGNetworks


def conv(in_ch: int, out_ch: int, k: int) -> int:
    return in_ch * out_ch * k * k + out_ch


def fc(a: int, b: int) -> int:
    return a * b + b


def test_64_pixel_frames_shrink_to_4x4_maps_through_the_ddpg_convs():
    sizes = [64]
    for k, s in ((8, 4), (4, 2), (3, 1)):
        sizes.append(conv_out_size(sizes[-1], k, s))
    assert sizes == [64, 15, 6, 4]
    trunk = make_trunk(DDPGConfig(network="original_cnn", sensor_fusion=False), ObsSpec(3, True))
    assert trunk.out_dim == 64 * 4 * 4 == 1024
    image = torch.zeros(2, 3, 64, 64, dtype=torch.uint8)
    assert trunk(image, torch.zeros(2, 6)).shape == (2, 1024)
    proposed = make_trunk(DDPGConfig(), ObsSpec(3, True))
    assert proposed(image, torch.zeros(2, 6)).shape == (2, 64 + 6)


def test_global_pooling_is_average_or_max_over_each_map():
    maps = torch.arange(2 * 3 * 4 * 4, dtype=torch.float32).view(2, 3, 4, 4)
    torch.testing.assert_close(global_pool(maps, "avg"), maps.mean(dim=(2, 3)))
    torch.testing.assert_close(global_pool(maps, "max"), maps.flatten(2).max(dim=2).values)
    avg = make_trunk(DDPGConfig(pooling="avg"), ObsSpec(3, True))
    mx = make_trunk(DDPGConfig(pooling="max"), ObsSpec(3, True))
    mx.load_state_dict(avg.state_dict())
    image = torch.randint(0, 256, (2, 3, 64, 64), dtype=torch.uint8)
    assert not torch.allclose(avg(image, torch.zeros(2, 6)), mx(image, torch.zeros(2, 6)))


def test_described_ddpg_networks_have_the_counts_of_their_layers():
    convs = conv(3, 32, 8) + conv(32, 64, 4) + conv(64, 64, 3)
    assert convs == 75_936
    mlpconv_extra = 2 * conv(64, 64, 1)
    critic_fc = fc(1024, 400) + fc(402, 300) + fc(300, 1)
    actor_fc = fc(1024, 400) + fc(400, 300) + fc(300, 2)
    original = 2 * convs + critic_fc + actor_fc
    pooled_critic_fc = fc(64, 400) + fc(402, 300) + fc(300, 1)
    pooled_actor_fc = fc(64, 400) + fc(400, 300) + fc(300, 2)
    proposed = 2 * (convs + mlpconv_extra) + pooled_critic_fc + pooled_actor_fc
    assert (original, proposed) == (1_213_975, 462_615)
    spec = ObsSpec(3, True)
    like = {"sharing": "none", "sensor_fusion": False}
    count = params.count_parameters
    assert count(DDPGNetworks(DDPGConfig(network="original_cnn", **like), spec)) == original
    assert count(DDPGNetworks(DDPGConfig(network="proposed", **like), spec)) == proposed
    shared = convs + mlpconv_extra + pooled_critic_fc + pooled_actor_fc + 2 * 400 * 6
    assert count(DDPGNetworks(DDPGConfig(), spec)) == shared


def test_thesis_reading_reproduces_fig_3_2_and_fig_4_2():
    before, after = params.thesis_reading(1)
    assert (before, after) == (1_060_600, 292_600)
    assert round(params.reduction(1_060_000, 292_000), 1) == 72.5
    for tasks, thesis in ((3, 81.6), (12, 85.1)):
        assert round(params.reduction(*params.thesis_reading(tasks)), 1) == thesis


def test_our_reductions_are_pinned():
    single = {r.label: round(r.reduction_pct, 1) for r in params.single_task_rows()}
    assert single["described: no sensors, no sharing"] == 61.9
    assert single["described: §3.7 (+sensors, shared conv)"] == 68.6
    described = {g: round(d.reduction_pct, 1) for g, _, d in params.multi_task_rows()}
    assert described == {1: 73.9, 3: 86.8, 6: 90.0, 12: 91.6}


def test_hddpg_network_has_the_section_5_5_layers():
    net = HDDPGNetworks(HDDPGConfig(), ObsSpec(4, True))
    parts = params.hddpg_breakdown()
    assert parts["shared conv (3 layers)"] == conv(4, 32, 8) + conv(32, 64, 4) + conv(64, 64, 3)
    assert parts["meta critic (FC 512-256-G)"] == fc(1024 + 6, 512) + fc(512, 256) + fc(256, 4)
    assert parts["basic mlpconv"] == conv(64, 64, 3) + 2 * conv(64, 64, 1)
    assert parts["basic critic (FC 300-300-G)"] == fc(64 + 6, 300) + fc(302, 300) + fc(300, 4)
    assert parts["4 actors (FC 200-150-2 each)"] == 4 * (fc(70, 200) + fc(200, 150) + fc(150, 2))
    assert parts["total"] == params.count_parameters(net) == 1_075_472
    maps = net.acting.shared_maps(torch.zeros(2, 4, 64, 64, dtype=torch.uint8))
    assert [tuple(m.shape[1:]) for m in maps] == [(32, 15, 15), (64, 6, 6), (64, 4, 4)]
    assert net.acting.basic_features(maps, torch.zeros(2, 6)).shape == (2, 70)


def test_grouped_actors_equal_separate_actors():
    torch.manual_seed(0)
    actors = GroupedMlp(5, 7, (11, 13), 2, 3e-3)
    x = torch.randn(9, 7)
    together = actors(x)
    for g in range(5):
        torch.testing.assert_close(together[g], actors.forward_one(g, x))


def test_critic_heads_at_their_own_actions_equal_full_critic_evaluations():
    torch.manual_seed(0)
    critic = ActionCritic(7, 2, (16, 12), 3, action_layer=1, out_init=3e-3)
    features, actions = torch.randn(5, 7), torch.randn(3, 5, 2)
    per_head = critic.per_head(features, actions)
    for g in range(3):
        torch.testing.assert_close(per_head[g], critic(features, actions[g])[:, g])


def test_params_command_prints_both_readings_and_explains_the_difference():
    out = subprocess.run(
        [sys.executable, "-m", "agents.params"], capture_output=True, text=True, check=True
    ).stdout
    for text in ("1,060,600", "292,600", "−81.6 %", "−85.1 %", "1,213,975", "How to read"):
        assert text in out
    js = subprocess.run(
        [sys.executable, "-m", "agents.params", "--json"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    import json

    data = json.loads(js)
    assert data["multi_task"]["12"]["thesis_reading"]["thesis_pct"] == pytest.approx(85.1)
    assert np.isclose(data["hddpg"]["total"], 1_075_472)
