"""The strict config loader: a typo or a wrong type must fail with the key's path."""

from dataclasses import dataclass, field
from typing import Literal

import pytest

from hddpg.config import from_mapping, load_toml, to_mapping
from hddpg.errors import ConfigError


@dataclass(frozen=True)
class Inner:
    lr: float = 1e-3
    sizes: tuple[int, ...] = (400, 300)


@dataclass(frozen=True)
class Outer:
    name: str = "x"
    steps: int = 10
    pooling: Literal["avg", "max"] = "avg"
    seed: int | None = None
    inner: Inner = field(default_factory=Inner)


def test_defaults_and_overrides_round_trip():
    cfg = from_mapping(Outer, {"steps": 3, "inner": {"lr": 1, "sizes": [2, 3]}}, where="agent")
    assert cfg.steps == 3 and cfg.inner.lr == 1.0 and cfg.inner.sizes == (2, 3)
    assert from_mapping(Outer, to_mapping(cfg)) == cfg


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"stepz": 1}, "agent.stepz: unknown key"),
        ({"steps": "3"}, "agent.steps: expected an integer"),
        ({"steps": True}, "agent.steps: expected an integer"),
        ({"pooling": "mean"}, "agent.pooling: expected one of 'avg', 'max'"),
        ({"inner": {"lr": "fast"}}, "agent.inner.lr: expected a number"),
        ({"inner": {"sizes": [1, "a"]}}, "agent.inner.sizes[1]: expected an integer"),
        ({"seed": 1.5}, "agent.seed"),
    ],
)
def test_bad_values_name_the_key(data, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        from_mapping(Outer, data, where="agent")


def test_bad_toml_is_a_config_error(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("a = [1,\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_toml(p)
    with pytest.raises(ConfigError, match="does not exist"):
        load_toml(tmp_path / "missing.toml")


def test_dump_toml_writes_what_tomllib_reads_back(tmp_path):
    from hddpg.config import dump_toml

    data = {
        "run": {"id": "x", "seed": 3, "episodes": 5000},
        "agent": {"algorithm": "hddpg", "meta_lr": 0.0025, "balanced": True, "hidden": [512, 256]},
        "env": {"scenario": 'a "quoted" name'},
    }
    path = tmp_path / "x.toml"
    path.write_text(dump_toml(data))
    assert load_toml(path) == data
