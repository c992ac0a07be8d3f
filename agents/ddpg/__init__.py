"""Single-task DDPG (Lillicrap et al. 2016) with the original CNN or the proposed mlpconv
network (thesis §3), and as the compound-task baseline of Table 5-2."""
