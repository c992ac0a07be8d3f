"""TD3 (Fujimoto, van Hoof and Meger 2018, "Addressing Function Approximation Error in
Actor-Critic Methods"): DDPG with twin critics, target policy smoothing and delayed
policy updates — the baseline researchers now expect beside DDPG. It acts exactly as
DDPG does (``agents.ddpg.acting.DDPGPolicy``: μ(s) plus noise) and reuses DDPG's
networks and learner, adding only what the paper changes."""
