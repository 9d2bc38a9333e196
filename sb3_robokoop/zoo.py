"""RL Zoo integration.

``rl_zoo3`` keeps its algorithms in a hard-coded dict (``rl_zoo3.utils.ALGOS``) read for
``--algo`` choices before ``--gym-packages`` are imported, but it imports a module named
``custom_envs`` at start-up when one is importable. This package ships that module; it
calls :func:`register_with_zoo`, which

- adds ``robokoop`` to ``ALGOS`` (one dict, shared by ``train``, ``enjoy`` and the
  experiment manager), and its Optuna sampler to ``HYPERPARAMS_SAMPLER``;
- makes the evaluation env get the YAML file's ``env_kwargs`` when none are given on the
  command line (the zoo otherwise builds it with the command-line ones only);
- lets the sampler merge its policy options into the YAML ``policy_kwargs`` (the zoo
  replaces ``policy_kwargs`` wholesale with a sampler's).

``zoo_scripts/train.py`` and ``enjoy.py`` call the same function, then the zoo's own entry points.
"""

from __future__ import annotations

from typing import Any

_STATE: dict[str, Any] = {"policy_kwargs": {}}


def convert_robokoop_params(params: dict[str, Any]) -> dict[str, Any]:
    """Trial parameters -> RoboKoop keyword arguments (also used by the zoo to reload a trial)."""
    params = dict(params)
    mu_init, omega_init = params.pop("init_strategy").split("-")
    policy_kwargs = dict(_STATE["policy_kwargs"] or {})
    policy_kwargs.update(lqr_horizon=params.pop("lqr_horizon"), mu_init=mu_init, omega_init=omega_init)
    return {**params, "policy_kwargs": policy_kwargs}


def sample_robokoop_params(trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """Optuna search space: learning rate, critic and encoder tau, Koopman horizon and fit
    coefficient, LQR horizon and the eigenvalue initialisation strategy."""
    return convert_robokoop_params({
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True),
        "tau": trial.suggest_float("tau", 0.005, 0.05, log=True),
        "encoder_tau": trial.suggest_float("encoder_tau", 0.01, 0.1, log=True),
        "koopman_horizon": trial.suggest_int("koopman_horizon", 1, 10),
        "koopman_coef": trial.suggest_float("koopman_coef", 0.01, 1.0, log=True),
        "lqr_horizon": trial.suggest_int("lqr_horizon", 1, 10),
        "init_strategy": trial.suggest_categorical(
            "init_strategy", ["constant-increasing", "learnable-increasing", "constant-random", "learnable-random"]),
    })


def _patch_experiment_manager(manager_class) -> None:
    if getattr(manager_class, "_robokoop_patched", False):
        return
    original = manager_class._preprocess_hyperparams

    def _preprocess_hyperparams(self, hyperparams):
        out = original(self, hyperparams)
        if self._eval_env_kwargs_args is None:
            self.eval_env_kwargs = self.env_kwargs  # the YAML env_kwargs reach the eval env too
        _STATE["policy_kwargs"] = out[0].get("policy_kwargs", {})
        return out

    manager_class._preprocess_hyperparams = _preprocess_hyperparams
    manager_class._robokoop_patched = True


def register_with_zoo() -> None:
    """Make ``--algo robokoop`` known to an installed rl_zoo3 (idempotent; no-op without rl_zoo3)."""
    import sb3_robokoop  # noqa: F401  (registers the Gymnasium ids)
    from sb3_robokoop.robokoop import RoboKoop

    try:
        from rl_zoo3 import hyperparams_opt, utils
    except ImportError:
        return
    utils.ALGOS["robokoop"] = RoboKoop
    hyperparams_opt.HYPERPARAMS_SAMPLER["robokoop"] = sample_robokoop_params
    hyperparams_opt.HYPERPARAMS_CONVERTER["robokoop"] = convert_robokoop_params
    try:
        from rl_zoo3.exp_manager import ExperimentManager
    except ImportError:
        # Imported from inside rl_zoo3.exp_manager itself (e.g. by rl_zoo3.record_video, which imports the
        # experiment manager first): the class does not exist yet. Only training needs the patch, and the
        # zoo's training entry points import rl_zoo3.import_envs (and so this hook) before the manager.
        return
    _patch_experiment_manager(ExperimentManager)
