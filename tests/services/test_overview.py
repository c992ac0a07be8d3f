"""``hddpg runs`` (services/overview.py) on hand-made run folders: the status rules, where
the episode count comes from (manifest, a checkpoint older than manifests, run.json, the
tests), the best test. The same on a real run's folder: tests/e2e/test_follow_and_replay.py."""

from __future__ import annotations

import json
import shutil
import sys

import torch

from services.overview import best_test, list_runs, summarise
from services.runs import RunFolder

LEARNER = [sys.executable, "-m", "services.learner", "--config", "c.toml", "--run", "r1"]


def make_run(root, run="r1", *, target=100, commands=None, episodes_done=None):
    folder = RunFolder(root, run)
    folder.create('[agent]\nalgorithm = "hddpg"\n[env]\nscenario = "ApproachObject"\n')
    start = {"time": 1.0e9, "episodes": target, "commands": commands or {"learner-0": LEARNER}}
    if episodes_done is not None:
        start["episodes_done"] = episodes_done
    folder.write_info({"run": run, "algorithm": "hddpg", "scenario": "ApproachObject",
                       "starts": [start]})  # fmt: skip
    return folder


def checkpoint(folder, sequence, *, episodes, updates, manifest=True):
    stem = folder.checkpoints / f"ckpt-{sequence:012d}"
    torch.save({"episodes": episodes, "learner": {"update_count": updates}}, f"{stem}.pt")
    if manifest:
        totals = {"episodes": episodes, "updates": updates}
        (folder.checkpoints / f"{stem.name}.manifest.json").write_text(
            json.dumps({"checkpoint": f"{stem.name}.pt", "totals": totals})
        )


def test_a_run_is_running_while_a_process_it_recorded_lives_then_finished_or_stopped(tmp_path):
    folder = make_run(tmp_path)
    checkpoint(folder, 1, episodes=40, updates=400)
    checkpoint(folder, 2, episodes=100, updates=1000)
    others = [["bash"], [sys.executable, "-m", "services.learner", "--run", "r2"]]
    assert summarise(folder, [*others, LEARNER]).status == "running"
    row = summarise(folder, others)
    assert (row.status, row.episodes_done, row.episodes_target) == ("finished", 100, 100)
    assert (row.checkpoint, row.checkpoint_updates) == (2, 1000)

    checkpoint(folder, 3, episodes=120, updates=1200)
    make_run(tmp_path, target=500)  # resumed with a higher target, and stopped before it
    row = summarise(folder, others)
    assert (row.status, row.episodes_done, row.episodes_target) == ("stopped", 120, 500)


def test_a_service_started_by_hand_counts_for_its_own_runs_folder_only(tmp_path):
    folder = make_run(tmp_path, commands={})
    by_hand = [sys.executable, "-m", "services.sim", "--config", "x.toml", "--run", "r1"]
    assert summarise(folder, [by_hand]).status == "running"
    here = [*by_hand, "--runs-dir", str(tmp_path)]
    elsewhere = [*by_hand, "--runs-dir", str(tmp_path / "other")]
    assert summarise(folder, [here]).status == "running"
    assert summarise(folder, [elsewhere]).status == "stopped"


def test_episodes_come_from_the_checkpoint_then_run_json_then_the_tests(tmp_path):
    folder = make_run(tmp_path, episodes_done=77)
    checkpoint(folder, 4, episodes=60, updates=600, manifest=False)  # from before manifests
    (folder.checkpoints / "ckpt-000000000005.pt").write_bytes(b"not a checkpoint")
    row = summarise(folder, [])
    assert (row.episodes_done, row.checkpoint, row.checkpoint_updates) == (60, 4, 600)

    for p in folder.checkpoints.glob("ckpt-*"):
        p.unlink()
    row = summarise(folder, [])
    assert (row.episodes_done, row.episodes_done_is_lower_bound) == (77, False)
    assert row.checkpoint is None


def test_a_published_run_shows_its_tests_and_at_least_its_last_tests_episode(tmp_path):
    shutil.copytree("docs/results/cam3-seed0", tmp_path / "cam3-seed0")
    (tmp_path / "not-a-run").mkdir()
    (rows,) = list_runs(tmp_path)
    assert (rows.run, rows.status, rows.episodes_done, rows.episodes_done_is_lower_bound) == (
        "cam3-seed0", "stopped", 901, True
    )  # fmt: skip
    assert (rows.best_kind, rows.best_value, rows.best_episode) == ("compound", 1.0, 800)


def test_the_best_test_is_the_highest_success_then_the_earliest():
    results = [
        {"kind": "compound", "global_episode": 100, "success_rate": 0.5},
        {"kind": "compound", "global_episode": 200, "success_rate": 0.9},
        {"kind": "compound", "global_episode": 300, "success_rate": 0.9},
        {"kind": "basic", "global_episode": 300, "actor_reward_per_action": [1.0, 1.0]},
    ]
    assert best_test(results) == ("compound", 0.9, 200)
    basic = [
        {"kind": "basic", "global_episode": 0, "actor_reward_per_action": [0.1, 0.3]},
        {"kind": "basic", "global_episode": 50, "actor_reward_per_action": [0.5, 0.7]},
    ]
    assert best_test(basic) == ("basic", 0.6, 50)
    assert best_test([]) == (None, None, None)
