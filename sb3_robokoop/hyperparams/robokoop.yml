# RoboKoop on the paper's six dm-control tasks, with the paper's hyperparameters
# (appendix table "Hyperparameters and Configuration Details"): 100 px frames cropped to 84,
# frame stack 3, batch 128, buffer 100k, 1000 random steps, lr 1e-3, critic tau 0.01,
# encoder tau 0.05, 128 complex modes (256 reals), hidden 1024, Koopman horizon 5, fit coef 0.1.
#
# n_timesteps counts AGENT steps (after action repeat). The paper's budgets are environment
# steps: 100k env steps = 100_000 / action_repeat agent steps; 500k likewise.
#
# The CPU profile for a laptop is robokoop_cpu.yml beside this file (same ids, smaller crop and batch).

default: &paper
  policy: 'CnnPolicy'
  frame_stack: 3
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
  policy_kwargs: "dict(net_arch=[1024, 1024], features_extractor_kwargs=dict(features_dim=256, crop_size=84, frame_stack=3, num_layers=4, num_filters=32), lqr_horizon=5, mu_init='constant', omega_init='increasing')"

RoboKoop/cartpole-swingup-v0:
  <<: *paper
  # action repeat 8: 100k env steps = 12_500 agent steps; 500k = 62_500
  n_timesteps: 12500

RoboKoop/reacher-easy-v0:
  <<: *paper
  # action repeat 4: 100k env steps = 25_000; 500k = 125_000
  n_timesteps: 25000

RoboKoop/reacher-hard-v0:
  <<: *paper
  # action repeat 4: 100k env steps = 25_000; 500k = 125_000
  n_timesteps: 25000

RoboKoop/walker-walk-v0:
  <<: *paper
  # action repeat 2: 100k env steps = 50_000; 500k = 250_000
  n_timesteps: 50000

RoboKoop/ball_in_cup-catch-v0:
  <<: *paper
  # action repeat 4: 100k env steps = 25_000; 500k = 125_000
  n_timesteps: 25000

RoboKoop/cheetah-run-v0:
  <<: *paper
  # action repeat 4: 100k env steps = 25_000; 500k = 125_000
  n_timesteps: 25000

RoboKoop/LinearPointMass-v0:
  <<: *paper
  n_timesteps: 3000
  learning_starts: 250
  batch_size: 64
  policy_kwargs: "dict(net_arch=[256, 256], features_extractor_kwargs=dict(features_dim=64, crop_size=28, frame_stack=3, num_filters=16))"
