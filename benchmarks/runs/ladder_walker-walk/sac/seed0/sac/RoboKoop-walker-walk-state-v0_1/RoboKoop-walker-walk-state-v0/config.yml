!!python/object/apply:collections.OrderedDict
- - - n_timesteps
    - 50000
  - - policy
    - MlpPolicy
