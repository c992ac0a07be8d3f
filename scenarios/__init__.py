"""What each scenario is — names, tasks, settings, shapes — as pure data (no pybullet).

``scenarios.config.EnvConfig`` (every environment setting), ``scenarios.tasks`` (the basic
tasks and skill sets, judged from one step's motion) and ``scenarios.catalogue`` (the six
scenarios and ``env_spec``). The simulator (``services/sim/``) builds envs from these; the
learner and the evaluator read shapes from them without building one.
"""
