"""The algorithms by name: what the learner service, simulators and evaluator build."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from agents.ddpg.acting import DDPGPolicy
from agents.ddpg.config import DDPGConfig
from agents.ddpg.learning import DDPGLearner
from agents.dqn.acting import DQNPolicy
from agents.dqn.config import DQNConfig
from agents.dqn.learning import DQNLearner
from agents.hddpg.acting import HDDPGPolicy
from agents.hddpg.config import HDDPGConfig
from agents.hddpg.learning import HDDPGLearner
from agents.multi_ddpg.acting import MultiDDPGPolicy
from agents.multi_ddpg.config import MultiDDPGConfig
from agents.multi_ddpg.learning import MultiDDPGLearner
from hddpg.config import from_mapping
from hddpg.errors import ConfigError


@dataclass(frozen=True)
class AlgorithmSpec:
    """An algorithm's settings dataclass, its policy (acting) and its learner."""

    config_cls: type
    policy_cls: type
    learner_cls: type


ALGORITHMS: dict[str, AlgorithmSpec] = {
    "ddpg": AlgorithmSpec(DDPGConfig, DDPGPolicy, DDPGLearner),
    "multi_ddpg": AlgorithmSpec(MultiDDPGConfig, MultiDDPGPolicy, MultiDDPGLearner),
    "hddpg": AlgorithmSpec(HDDPGConfig, HDDPGPolicy, HDDPGLearner),
    "dqn": AlgorithmSpec(DQNConfig, DQNPolicy, DQNLearner),
}


def algorithm(name: str) -> AlgorithmSpec:
    """The named algorithm, or a ``ConfigError`` listing the known names."""
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ConfigError(
            f"algorithm: unknown {name!r} (known: {', '.join(sorted(ALGORITHMS))})"
        ) from None


def load_config(name: str, table: Mapping[str, Any] | None, where: str = "agent") -> Any:
    """The named algorithm's config from an experiment file's table (strict keys and types)."""
    return from_mapping(algorithm(name).config_cls, table, where=where)
