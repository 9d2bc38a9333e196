# SB3 SAC MlpPolicy with all of SB3's defaults on the state ids: the baseline of the state
# ladder (`experiments.py ladder`). n_timesteps counts agent steps (100k env steps).

RoboKoop/cartpole-swingup-state-v0:
  policy: 'MlpPolicy'
  n_timesteps: 12500

RoboKoop/reacher-easy-state-v0:
  policy: 'MlpPolicy'
  n_timesteps: 25000

RoboKoop/reacher-hard-state-v0:
  policy: 'MlpPolicy'
  n_timesteps: 25000

RoboKoop/walker-walk-state-v0:
  policy: 'MlpPolicy'
  n_timesteps: 50000

RoboKoop/ball_in_cup-catch-state-v0:
  policy: 'MlpPolicy'
  n_timesteps: 25000

RoboKoop/cheetah-run-state-v0:
  policy: 'MlpPolicy'
  n_timesteps: 25000
