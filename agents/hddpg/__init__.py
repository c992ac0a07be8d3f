"""h-DDPG (thesis §5): a meta critic (a DQN over the G actors) on top of multi-DDPG's
basic critic and actors, learned together in one thread."""
