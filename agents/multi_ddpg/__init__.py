"""multi-DDPG (thesis §4): one critic with G outputs training G actors at once."""
