RoboKoop/cheetah-run-state-v0:
  n_timesteps: 25000
  policy: MlpPolicy
