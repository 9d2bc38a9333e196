!!python/object/apply:collections.OrderedDict
- - - n_timesteps
    - 12500
  - - policy
    - MlpPolicy
