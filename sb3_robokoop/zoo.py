"""RL Zoo integration: adds ``robokoop`` to the zoo's algorithm table and hyperparameter samplers."""
