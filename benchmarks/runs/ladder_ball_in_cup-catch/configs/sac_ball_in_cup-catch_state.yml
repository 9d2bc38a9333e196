RoboKoop/ball_in_cup-catch-state-v0:
  n_timesteps: 25000
  policy: MlpPolicy
