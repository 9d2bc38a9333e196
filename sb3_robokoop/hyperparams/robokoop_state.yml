# RoboKoop from low-dimensional states (MlpPolicy) on the paper's six dm-control tasks:
# RoboKoop/<task>-state-v0, the flattened dm-control observation, same action repeat as the
# pixel ids. The paper's hyperparameters, with the encoder and critics sized for a state
# vector instead of a frame: Q nets [256, 256] (SB3 SAC's MlpPolicy default; the pixel
# profile's 1024-wide critic made a 100k-step cartpole run 24 min instead of ~7) and 32
# complex modes (features_dim 64: 34 ms per gradient step at one thread against 52 ms at
# 256; docs/choices.md, "The state policy's sizes"). n_timesteps counts agent steps.

default: &state
  policy: 'MlpPolicy'
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 128
  learning_rate: !!float 1e-3
  gamma: 0.99
  tau: 0.01
  encoder_tau: 0.05
  ent_coef: 'auto_0.1'
  alpha_lr: !!float 1e-4
  alpha_beta: 0.5
  koopman_horizon: 5
  koopman_coef: 0.1
  policy_kwargs: "dict(net_arch=[256, 256], features_extractor_kwargs=dict(features_dim=64), lqr_horizon=5)"

RoboKoop/cartpole-swingup-state-v0:
  <<: *state
  # action repeat 8: 100k env steps = 12_500 agent steps
  n_timesteps: 12500

RoboKoop/reacher-easy-state-v0:
  <<: *state
  n_timesteps: 25000

RoboKoop/reacher-hard-state-v0:
  <<: *state
  n_timesteps: 25000

RoboKoop/walker-walk-state-v0:
  <<: *state
  n_timesteps: 50000

RoboKoop/ball_in_cup-catch-state-v0:
  <<: *state
  n_timesteps: 25000

RoboKoop/cheetah-run-state-v0:
  <<: *state
  n_timesteps: 25000
