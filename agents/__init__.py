"""Networks and algorithms in plain torch: DDPG, multi-DDPG, h-DDPG and the DQN baseline.

Each algorithm lives in ``agents/<algo>/`` with ``config.py`` (one frozen dataclass whose
defaults are the thesis's table), ``networks.py``, ``acting.py`` (a ``Policy`` used by
simulators and the evaluator) and ``learning.py`` (a ``Learner`` used by the learner
service). Shared pieces live once in ``agents/common/``. No Zenoh, no pybullet here:
the same objects run in one process for a unit test or spread over many processes.
``agents.registry.ALGORITHMS`` names them; ``agents/README.md`` documents every choice
the thesis left open.
"""
