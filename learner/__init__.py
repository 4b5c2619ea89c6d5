"""Goal-SAGAIL and its baselines (DDPG+HER, DDPGfD+HER, Goal-GAIL) on gymnasium goal envs."""
