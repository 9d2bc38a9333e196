!!python/object/apply:collections.OrderedDict
- - - n_timesteps
    - 25000
  - - policy
    - MlpPolicy
