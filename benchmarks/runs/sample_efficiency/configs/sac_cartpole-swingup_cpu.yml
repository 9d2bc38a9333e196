RoboKoop/cartpole-swingup-v0:
  batch_size: 64
  buffer_size: 100000
  ent_coef: auto_0.1
  env_kwargs:
    height: 64
    width: 64
  frame_stack: 3
  gamma: 0.99
  learning_rate: 0.001
  learning_starts: 1000
  n_timesteps: 12500
  optimize_memory_usage: false
  policy: CnnPolicy
  policy_kwargs: dict(net_arch=[1024, 1024])
  tau: 0.01
