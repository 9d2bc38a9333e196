!!python/object/apply:collections.OrderedDict
- - - alpha_beta
    - 0.5
  - - alpha_lr
    - 0.0001
  - - batch_size
    - 64
  - - bf16
    - false
  - - buffer_size
    - 100000
  - - encoder_tau
    - 0.05
  - - ent_coef
    - auto_0.1
  - - env_kwargs
    - height: 72
      shadow_size: 1024
      width: 72
  - - frame_stack
    - 3
  - - gamma
    - 0.99
  - - koopman_coef
    - 0.1
  - - koopman_horizon
    - 5
  - - learning_rate
    - 0.001
  - - learning_starts
    - 1000
  - - n_step
    - 3
  - - n_timesteps
    - 25000
  - - policy
    - CnnPolicy
  - - policy_kwargs
    - dict(net_arch=[1024, 1024], features_extractor_kwargs=dict(features_dim=64,
      crop_size=64, frame_stack=3, num_layers=4, num_filters=32, channels_last=True,
      conv_strides=(2, 2, 1, 1)), lqr_horizon=5, self_predictive=True, actor_head_centring=True)
  - - tau
    - 0.01
