"""The algorithms by name: what the learner service, simulators and evaluator build."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Generic, Protocol, TypeAlias, TypeVar

import torch

from agents.common.spec import ObsSpec
from agents.core import AgentConfig, Learner, Policy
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

C = TypeVar("C", bound=AgentConfig)
C_contra = TypeVar("C_contra", bound=AgentConfig, contravariant=True)
P = TypeVar("P", bound=Policy)
P_co = TypeVar("P_co", bound=Policy, covariant=True)
L = TypeVar("L", bound=Learner)
L_co = TypeVar("L_co", bound=Learner, covariant=True)


class PolicyFactory(Protocol[C_contra, P_co]):
    """How a policy is built: every ``agents/<algo>/acting.py`` policy class fits."""

    def __call__(
        self, config: C_contra, spec: ObsSpec, device: str | torch.device | None = ...
    ) -> P_co: ...


class LearnerFactory(Protocol[C_contra, L_co]):
    """How a learner is built: every ``agents/<algo>/learning.py`` learner class fits."""

    def __call__(
        self, config: C_contra, spec: ObsSpec, device: str | torch.device | None = ...
    ) -> L_co: ...


@dataclass(frozen=True)
class AlgorithmSpec(Generic[C, P, L]):
    """An algorithm's settings dataclass ``C``, its policy ``P`` (acting) and its learner
    ``L``. ``make_policy`` / ``make_learner`` take any ``AgentConfig`` (what an
    experiment file holds) and check that it is this algorithm's ``C``."""

    name: str
    config_cls: type[C]
    policy_cls: PolicyFactory[C, P]
    learner_cls: LearnerFactory[C, L]

    def config(self, config: AgentConfig) -> C:
        """``config`` as this algorithm's config, or a ``ConfigError`` naming both."""
        if not isinstance(config, self.config_cls):
            raise ConfigError(
                f"agent: {self.name} takes a {self.config_cls.__name__}, "
                f"got a {type(config).__name__}"
            )
        return config

    def make_policy(
        self, config: AgentConfig, spec: ObsSpec, device: str | torch.device | None = "cpu"
    ) -> P:
        return self.policy_cls(self.config(config), spec, device)

    def make_learner(
        self, config: AgentConfig, spec: ObsSpec, device: str | torch.device | None = None
    ) -> L:
        return self.learner_cls(self.config(config), spec, device)


AnyAlgorithm: TypeAlias = (
    AlgorithmSpec[DDPGConfig, DDPGPolicy, DDPGLearner]
    | AlgorithmSpec[MultiDDPGConfig, MultiDDPGPolicy, MultiDDPGLearner]
    | AlgorithmSpec[HDDPGConfig, HDDPGPolicy, HDDPGLearner]
    | AlgorithmSpec[DQNConfig, DQNPolicy, DQNLearner]
)
"""One entry of ``ALGORITHMS``: its policy is a ``Policy``, its learner a ``Learner``."""

ALGORITHMS: dict[str, AnyAlgorithm] = {
    "ddpg": AlgorithmSpec("ddpg", DDPGConfig, DDPGPolicy, DDPGLearner),
    "multi_ddpg": AlgorithmSpec("multi_ddpg", MultiDDPGConfig, MultiDDPGPolicy, MultiDDPGLearner),
    "hddpg": AlgorithmSpec("hddpg", HDDPGConfig, HDDPGPolicy, HDDPGLearner),
    "dqn": AlgorithmSpec("dqn", DQNConfig, DQNPolicy, DQNLearner),
}


def algorithm(name: str) -> AnyAlgorithm:
    """The named algorithm, or a ``ConfigError`` listing the known names."""
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ConfigError(
            f"algorithm: unknown {name!r} (known: {', '.join(sorted(ALGORITHMS))})"
        ) from None


def load_config(name: str, table: Mapping[str, object] | None, where: str = "agent") -> AgentConfig:
    """The named algorithm's config from an experiment file's table (strict keys and types)."""
    config: AgentConfig = from_mapping(algorithm(name).config_cls, table, where=where)
    return config
