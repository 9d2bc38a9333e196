RoboKoop/walker-walk-state-v0:
  n_timesteps: 50000
  policy: MlpPolicy
