RoboKoop/cartpole-swingup-state-v0:
  n_timesteps: 12500
  policy: MlpPolicy
