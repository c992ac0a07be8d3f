"""TensorBoard files (services/board.py), read back with TensorBoard's own reader: what
each service's figures are called, the off switch, a resumed learner's purge, and the
``hddpg board`` command line. The files a real run writes: tests/e2e/test_follow_and_replay.py."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from hddpg.errors import ConfigError
from hddpg.metrics import COUNTER, EXPLORATION, GAUGE, HEALTH, LOSS, Figures, Q
from protocol.messages import EvalResult
from runstore.folder import RunFolder
from services.board import Board, eval_scalars, writer_name
from services.config import load_experiment
from tools.board import board_command


def read(path) -> EventAccumulator:
    acc = EventAccumulator(str(path))
    acc.Reload()
    return acc


def points(acc: EventAccumulator, tag: str) -> list[tuple[int, float]]:
    return [(e.step, e.value) for e in acc.Scalars(tag)]


def test_learner_figures_are_filed_by_their_declared_family_at_the_update_count(tmp_path):
    folder = RunFolder(tmp_path, "r1")
    board = Board(folder, "learner")
    health = Figures()
    health.record_each({"alive.meta_fc1": 0.75, "meta_q.choice_0": 0.5}, HEALTH)
    for updates in (0, 10, 20):
        m = Figures()
        m.record("updates", updates, COUNTER)
        m.record("episodes", updates // 10, COUNTER)
        m.record("updates_per_s", 5.0 + updates, GAUGE)
        m.record("policy_lag_versions_mean", 1.25, GAUGE)
        m.record("epsilon", 0.9, EXPLORATION)
        m.record("sigma_3", 0.3, EXPLORATION)
        m.record("meta_critic_loss", 0.01 * updates, LOSS)
        m.record("q_mean_2", -1.5, Q)
        m.record("looks_like_q_mean_but_is_a_loss", 2.0, LOSS)  # the family, not the name
        m.record("credit", None, GAUGE)  # no value: no point
        m.include(health, board=False)  # written when measured, not with the metrics
        board.figures(updates, m)
    board.figures(15, health)
    board.close()

    acc = read(folder.path / "tb" / "learner")
    assert set(acc.Tags()["scalars"]) == {
        "learner/updates", "learner/episodes", "learner/updates_per_s",
        "learner/policy_lag_versions_mean", "exploration/epsilon", "exploration/sigma_3",
        "loss/meta_critic_loss", "q/q_mean_2", "loss/looks_like_q_mean_but_is_a_loss",
        "health/alive.meta_fc1", "health/meta_q.choice_0",
    }  # fmt: skip
    assert points(acc, "learner/updates_per_s") == [(0, 5.0), (10, 15.0), (20, 25.0)]
    assert points(acc, "learner/episodes") == [(0, 0.0), (10, 1.0), (20, 2.0)]
    assert points(acc, "health/alive.meta_fc1") == [(15, 0.75)]
    assert points(acc, "loss/meta_critic_loss")[-1] == (20, pytest.approx(0.2))


def test_a_figure_marked_for_the_wire_only_leaves_no_point_and_a_sim_files_under_sim(tmp_path):
    folder = RunFolder(tmp_path, "r1")
    board = Board(folder, "sim-2", section="sim")
    m = Figures()
    m.record("env_steps", 120, COUNTER)
    m.record("return_mean", 0.5, GAUGE)
    m.record("weights_checksum", 12345.0, GAUGE, board=False)
    m.record("epsilon", 0.3, EXPLORATION, board=False)
    board.figures(7, m)
    board.close()
    acc = read(folder.path / "tb" / "sim-2")
    assert set(acc.Tags()["scalars"]) == {"sim/env_steps", "sim/return_mean"}
    assert points(acc, "sim/env_steps") == [(7, 120.0)]


def test_nan_and_infinite_values_leave_no_point_and_the_finite_ones_stay(tmp_path):
    """A NaN loss or an infinite rate must not reach TensorBoard (it draws NaN as a gap
    that hides the curve's scale and inf breaks its axis): no point at that step."""
    board = Board(RunFolder(tmp_path, "r1"), "learner")
    bad = (float("nan"), float("inf"), float("-inf"), np.float32("nan"), np.float64("inf"))
    for step, value in enumerate(bad):
        board.scalars(step, {"loss/critic": value, "learner/updates_per_s": 1.0 + step})
    board.scalars(len(bad), {"loss/critic": 0.5})
    board.close()
    acc = read(tmp_path / "r1" / "tb" / "learner")
    assert points(acc, "loss/critic") == [(len(bad), 0.5)]
    assert points(acc, "learner/updates_per_s") == [(s, 1.0 + s) for s in range(len(bad))]


def test_a_test_result_is_filed_at_its_global_episode_with_each_actors_score(tmp_path):
    basic = EvalResult(
        kind="basic", episodes=10, weights_version=3, update_count=300, global_episode=40,
        reward_mean=0.5, reward_std=0.25, steps_mean=9.0,
        actor_reward_per_action=(0.25, 0.75),
        details={"fwd.reward_per_action": 0.25, "fwd.crash_rate": 0.5},
    )  # fmt: skip
    compound = EvalResult(
        kind="compound", episodes=10, weights_version=3, update_count=300, global_episode=40,
        reward_mean=2.5, reward_std=1.5, steps_mean=7.0, success_rate=0.3,
        details={"crash_rate": 0.2},
    )  # fmt: skip
    folder = RunFolder(tmp_path, "r1")
    board = Board(folder, "evaluator")
    board.scalars(40, eval_scalars(basic, ("fwd", "left")))
    board.scalars(40, eval_scalars(compound))
    board.close()

    acc = read(folder.path / "tb" / "evaluator")
    assert points(acc, "basic/fwd/reward_per_action") == [(40, 0.25)]
    assert points(acc, "basic/left/reward_per_action") == [(40, 0.75)]
    assert points(acc, "basic/fwd/crash_rate") == [(40, 0.5)]
    assert points(acc, "compound/success_rate") == [(40, pytest.approx(0.3))]
    assert points(acc, "compound/reward_std") == [(40, 1.5)]
    assert points(acc, "compound/steps_mean") == [(40, 7.0)]
    assert points(acc, "compound/crash_rate") == [(40, pytest.approx(0.2))]
    assert points(acc, "compound/update_count") == [(40, 300.0)]


def test_a_resumed_learner_purges_the_points_past_its_checkpoint(tmp_path):
    folder = RunFolder(tmp_path, "r1")
    first = Board(folder, "learner")
    for step in range(0, 100, 10):
        first.scalars(step, {"learner/x": 1.0})
    first.close()
    resumed = Board(folder, "learner", purge_step=50)  # the checkpoint was at update 50
    for step in range(50, 80, 10):
        resumed.scalars(step, {"learner/x": 2.0})
    resumed.close()

    got = points(read(folder.path / "tb" / "learner"), "learner/x")
    assert got == [(0, 1.0), (10, 1.0), (20, 1.0), (30, 1.0), (40, 1.0),
                   (50, 2.0), (60, 2.0), (70, 2.0)]  # fmt: skip


def test_tensorboard_off_in_the_experiment_writes_nothing(tmp_path):
    exp = load_experiment("configs/smoke.toml", overrides=["run.tensorboard=false"])
    assert exp.run.tensorboard is False
    assert load_experiment("configs/smoke.toml").run.tensorboard is True
    board = Board(RunFolder(tmp_path, "r1"), "sim-0", enabled=exp.run.tensorboard)
    board.scalars(1, {"sim/episode_return": 1.0})
    board.close()
    assert not (tmp_path / "r1" / "tb").exists()


def test_each_process_has_its_own_folder():
    assert writer_name("learner", "0") == "learner"
    assert writer_name("evaluator", "0") == "evaluator"
    assert writer_name("evaluator", "b") == "evaluator-b"
    assert writer_name("sim", "0") == "sim-0"


def test_board_serves_this_machine_only_on_the_runs_or_the_named_runs(tmp_path):
    for run in ("a", "b"):
        (tmp_path / run / "tb").mkdir(parents=True)
    (tmp_path / "c").mkdir()

    def command(*runs: str) -> list[str]:
        ns = argparse.Namespace(runs=list(runs), runs_dir=str(tmp_path), host="localhost",
                                port=6123)  # fmt: skip
        return board_command(ns)

    whole = command()
    assert whole[whole.index("--logdir") + 1] == str(tmp_path)
    assert whole[whole.index("--host") + 1] == "localhost" and "--bind_all" not in whole
    some = command("a", "b")
    assert some[some.index("--logdir_spec") + 1] == f"a:{tmp_path}/a/tb,b:{tmp_path}/b/tb"
    with pytest.raises(ConfigError, match="run 'c' has no TensorBoard files"):
        command("c")
    with pytest.raises(ConfigError, match="RUN"):
        command("../etc")
