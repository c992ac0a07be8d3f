"""``hddpg sim show`` writes the scenario and skills pictures."""

from __future__ import annotations

import cv2
import pytest

from hddpg.errors import ConfigError
from services.sim.show import main


def test_show_writes_a_scenario_picture_and_the_skills_picture(tmp_path):
    assert main(["ApproachTarget", "Basic12", "--episodes", "2", "--out", str(tmp_path)]) == 0
    for name in ("ApproachTarget.png", "basic12_skills.png"):
        image = cv2.imread(str(tmp_path / name))
        assert image is not None, name
        h, w, _ = image.shape
        assert h > 400 and w > 800
        assert image.std() > 20  # a picture, not a blank canvas


def test_show_refuses_unknown_scenarios_and_basic_sets_without_a_figure(tmp_path):
    with pytest.raises(ConfigError, match="scenario"):
        main(["Maze", "--out", str(tmp_path)])
    with pytest.raises(ConfigError, match="skills figure"):
        main(["Basic3", "--out", str(tmp_path)])


def test_show_needs_an_algorithm_for_loaded_weights(tmp_path):
    weights = tmp_path / "w.npz"
    weights.write_bytes(b"")
    with pytest.raises(ConfigError, match="--algorithm"):
        main(["ApproachObject", "--weights", str(weights), "--out", str(tmp_path)])


def test_show_drives_a_trained_policy_loaded_from_exported_weights(tmp_path):
    import numpy as np

    from agents.common.spec import ObsSpec
    from agents.registry import ALGORITHMS

    spec = ALGORITHMS["hddpg"]
    learner = spec.learner_cls(spec.config_cls(), ObsSpec(4, True), device="cpu")
    np.savez(tmp_path / "hddpg.npz", **learner.export_weights())
    argv = ["ApproachObject", "--episodes", "1", "--frames", "2", "--out", str(tmp_path)]
    assert main([*argv, "--weights", str(tmp_path / "hddpg.npz"), "--algorithm", "hddpg"]) == 0
    assert cv2.imread(str(tmp_path / "ApproachObject.png")) is not None
