RoboKoop/cartpole-swingup-state-v0:
  alpha_beta: 0.5
  alpha_lr: 0.0001
  batch_size: 128
  buffer_size: 100000
  encoder_tau: 0.05
  ent_coef: auto_0.1
  gamma: 0.99
  koopman_coef: 0.1
  koopman_horizon: 5
  learning_rate: 0.001
  learning_starts: 1000
  n_timesteps: 12500
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[256, 256], features_extractor_kwargs=dict(features_dim=64),
    lqr_horizon=5, actor_head_centring=True)
  tau: 0.01
