# SB3 SAC "CnnPolicy" from pixels on the same envs: the baseline through the same command.
# Same frames (100 px; SB3's NatureCNN needs >= 36 px and does not crop), frame stack,
# buffer, batch and budgets as robokoop.yml. n_timesteps counts agent steps. The experiments'
# `sac` arm trains on the frames RoboKoop's profile crops to and with its batch (zoo_scripts/registry.py,
# variant_config): 64 px and batch 64 on the CPU profile, 84 px and batch 128 on the paper's.

default: &sac
  policy: 'CnnPolicy'
  frame_stack: 3
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 128
  learning_rate: !!float 1e-3
  gamma: 0.99
  tau: 0.01
  ent_coef: 'auto_0.1'
  optimize_memory_usage: false
  policy_kwargs: "dict(net_arch=[1024, 1024])"

RoboKoop/cartpole-swingup-v0:
  <<: *sac
  n_timesteps: 12500

RoboKoop/reacher-easy-v0:
  <<: *sac
  n_timesteps: 25000

RoboKoop/reacher-hard-v0:
  <<: *sac
  n_timesteps: 25000

RoboKoop/walker-walk-v0:
  <<: *sac
  n_timesteps: 50000

RoboKoop/ball_in_cup-catch-v0:
  <<: *sac
  n_timesteps: 25000

RoboKoop/cheetah-run-v0:
  <<: *sac
  n_timesteps: 25000
