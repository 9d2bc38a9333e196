# RoboKoop CPU profile: the paper's method and hyperparameters, sized for a laptop CPU.
# Changes from robokoop.yml: 72 px frames cropped to 64, rendered with a 1024 px shadow map, batch 64,
# a 64-dim latent (32 complex modes; the paper's 256 learned less here), a second stride-2 convolution
# (conv_strides 2, 2, 1, 1: as good over 3 seeds at 0.43x the gradient step), 3-step TD targets (n_step 3:
# higher at 100k over 3 seeds at no cost per step), the SPR-form latent loss (self_predictive: the Koopman
# rollout trains the encoder against EMA targets; higher at 100k over 5 seeds at 1.03x the step) and
# channels_last convolutions, in float32 (bf16 autocast learned less on a CPU with native bf16).
# The measurement behind each: docs/choices.md. n_timesteps counts agent steps (see robokoop.yml).

default: &cpu
  policy: 'CnnPolicy'
  frame_stack: 3
  env_kwargs: {height: 72, width: 72, shadow_size: 1024}  # 1024 px shadow map: frames 1.45x faster, 0.005-0.1% of pixels differ
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 64
  learning_rate: !!float 1e-3
  gamma: 0.99
  n_step: 3  # the critic's target: a 3-step return (DrQ-v2's n), from the sequences the prediction loss samples
  tau: 0.01
  encoder_tau: 0.05
  ent_coef: 'auto_0.1'
  alpha_lr: !!float 1e-4
  alpha_beta: 0.5
  koopman_horizon: 5
  koopman_coef: 0.1
  bf16: False  # float32: "auto" (bf16 autocast where the CPU has native bf16) halves the step there but learned less
  policy_kwargs: "dict(net_arch=[1024, 1024], features_extractor_kwargs=dict(features_dim=64, crop_size=64, frame_stack=3, num_layers=4, num_filters=32, channels_last=True, conv_strides=(2, 2, 1, 1)), lqr_horizon=5, self_predictive=True)"

RoboKoop/cartpole-swingup-v0:
  <<: *cpu
  # 100k env steps (action repeat 8)
  n_timesteps: 12500

RoboKoop/reacher-easy-v0:
  <<: *cpu
  n_timesteps: 25000

RoboKoop/reacher-hard-v0:
  <<: *cpu
  n_timesteps: 25000

RoboKoop/walker-walk-v0:
  <<: *cpu
  n_timesteps: 50000

RoboKoop/ball_in_cup-catch-v0:
  <<: *cpu
  n_timesteps: 25000

RoboKoop/cheetah-run-v0:
  <<: *cpu
  n_timesteps: 25000
  learning_rate: !!float 2e-4  # CURL's and DrQ's cheetah-run rate (1e-3 elsewhere); measured: docs/choices.md

RoboKoop/LinearPointMass-v0:
  <<: *cpu
  env_kwargs: {}  # 32 px blobs: no dm-control renderer
  n_timesteps: 3000
  learning_starts: 250
  policy_kwargs: "dict(net_arch=[256, 256], features_extractor_kwargs=dict(features_dim=64, crop_size=28, frame_stack=3, num_filters=16, channels_last=True))"
