"""The algorithms by name: what the learner service, simulators and evaluator build, and
what they test. ``AlgorithmSpec`` is the only place that knows an algorithm: services ask
its spec (``tests_basic``, ``check_fits``, ``make_policy`` ...) and never compare names,
so adding an algorithm is a folder under ``agents/`` and one line of ``ALGORITHMS``."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Generic, Protocol, TypeAlias, TypeVar

import torch

from agents.common.evaluation import ActorPerTask, FixedSkills, OneActor, TaskSet, Tests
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
from agents.td3.config import TD3Config
from agents.td3.learning import TD3Learner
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
    ``L``, what it is tested on and needs of an environment (``tests``, one of
    ``agents.common.evaluation``'s families), and its ``label`` for people.

    Every method takes any ``AgentConfig`` (what an experiment file holds) and checks that
    it is exactly this algorithm's ``C`` (a subclass is another algorithm's config: TD3's
    is DDPG's plus three settings). ``eval_policy_cls`` is the policy the evaluator and
    the held-out tests act with, noise-free (None: ``policy_cls``). ``chooser_gamma`` reads
    the discount of the critic that chooses among actors (h-DDPG's meta critic, DQN's Q
    over its fixed skills; None: the algorithm has no such choice), which the held-out
    tests' Monte-Carlo check of the chooser's values needs."""

    name: str
    config_cls: type[C]
    policy_cls: PolicyFactory[C, P]
    learner_cls: LearnerFactory[C, L]
    tests: Tests[C]
    label: str
    eval_policy_cls: PolicyFactory[C, P] | None = None
    chooser_gamma_of: Callable[[C], float] | None = None

    def config(self, config: AgentConfig) -> C:
        """``config`` as this algorithm's config, or a ``ConfigError`` naming both."""
        if type(config) is not self.config_cls:
            raise ConfigError(
                f"agent: {self.name} takes a {self.config_cls.__name__}, "
                f"got a {type(config).__name__}"
            )
        return config

    def make_policy(
        self, config: AgentConfig, spec: ObsSpec, device: str | torch.device | None = "cpu"
    ) -> P:
        """The policy simulators act with."""
        return self.policy_cls(self.config(config), spec, device)

    def make_eval_policy(
        self, config: AgentConfig, spec: ObsSpec, device: str | torch.device | None = "cpu"
    ) -> P:
        """The policy the evaluator, held-out tests and ``hddpg play`` act with."""
        factory = self.eval_policy_cls or self.policy_cls
        return factory(self.config(config), spec, device)

    def make_learner(
        self, config: AgentConfig, spec: ObsSpec, device: str | torch.device | None = None
    ) -> L:
        """The learner the learner service updates."""
        return self.learner_cls(self.config(config), spec, device)

    def chooser_gamma(self, config: AgentConfig) -> float | None:
        """The discount of the critic that chooses among actors (None: no chooser)."""
        read = self.chooser_gamma_of
        return None if read is None else float(read(self.config(config)))

    # -- what it is tested on (``agents.common.evaluation``) ----------------------------
    def tests_basic(self, config: AgentConfig) -> bool:
        """Whether the evaluator tests each actor on its own basic task."""
        return self.tests.basic(self.config(config))

    def tests_compound(self, config: AgentConfig) -> bool:
        """Whether the agent acts for the compound task (tested where the env has one)."""
        return self.tests.compound(self.config(config))

    def actor_tasks(self, config: AgentConfig, env: TaskSet) -> tuple[str, ...]:
        """The basic task each actor is scored on, in actor order."""
        return self.tests.actor_tasks(self.config(config), env)

    def actor_names(self, config: AgentConfig, env: TaskSet) -> tuple[str, ...]:
        """What each actor is called in films and figures."""
        return self.tests.actor_names(self.config(config), env)

    def check_fits(self, config: AgentConfig, env: TaskSet) -> None:
        """A one-line ``ConfigError`` unless the agent fits ``env``."""
        self.tests.check_fits(self.config(config), env)


AnyAlgorithm: TypeAlias = (
    AlgorithmSpec[DDPGConfig, DDPGPolicy, DDPGLearner]
    | AlgorithmSpec[MultiDDPGConfig, MultiDDPGPolicy, MultiDDPGLearner]
    | AlgorithmSpec[HDDPGConfig, HDDPGPolicy, HDDPGLearner]
    | AlgorithmSpec[DQNConfig, DQNPolicy, DQNLearner]
    | AlgorithmSpec[TD3Config, DDPGPolicy, TD3Learner]
)
"""One entry of ``ALGORITHMS``: its policy is a ``Policy``, its learner a ``Learner``."""

ALGORITHMS: dict[str, AnyAlgorithm] = {
    "ddpg": AlgorithmSpec("ddpg", DDPGConfig, DDPGPolicy, DDPGLearner, OneActor(), "DDPG"),
    "multi_ddpg": AlgorithmSpec(
        "multi_ddpg",
        MultiDDPGConfig,
        MultiDDPGPolicy,
        MultiDDPGLearner,
        ActorPerTask(),
        "multi-DDPG",
    ),
    "hddpg": AlgorithmSpec(
        "hddpg",
        HDDPGConfig,
        HDDPGPolicy,
        HDDPGLearner,
        ActorPerTask(compound_task=True),
        "h-DDPG",
        chooser_gamma_of=lambda c: c.meta_gamma,
    ),
    "dqn": AlgorithmSpec(
        "dqn",
        DQNConfig,
        DQNPolicy,
        DQNLearner,
        FixedSkills("DQN"),
        "DQN",
        chooser_gamma_of=lambda c: c.gamma,
    ),
    "td3": AlgorithmSpec("td3", TD3Config, DDPGPolicy, TD3Learner, OneActor(), "TD3"),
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
