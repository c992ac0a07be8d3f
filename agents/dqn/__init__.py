"""DQN (Mnih et al. 2015) over the four fixed skills of §5.8: the discrete baseline."""
