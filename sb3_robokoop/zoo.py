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

- gives ``--algo robokoop`` a default ``-conf``: the bundled profile that fits the device
  (``sb3_robokoop/hyperparams/robokoop_cpu.yml`` on a CPU, the paper's ``robokoop.yml``
  with a GPU), where the zoo would look for ``hyperparams/robokoop.yml`` inside its own
  package and fail; an explicit ``-conf`` wins, and the log says which file was used.

``zoo_scripts/train.py`` and ``enjoy.py`` call the same function, then the zoo's own entry points.
``train.py --checkpoint-dir DIR`` also calls :func:`use_atomic_checkpoints`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

_STATE: dict[str, Any] = {"policy_kwargs": {}}
#: The hyperparameter files shipped with the package (package data).
HYPERPARAMS = Path(__file__).resolve().parent / "hyperparams"


def default_config(device: str = "auto") -> tuple[Path, str]:
    """The bundled RoboKoop profile for ``device`` and why: the paper's on a GPU, the CPU profile otherwise.

    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``, as the zoo's ``--device``.
    """
    import torch as th

    gpu = th.cuda.is_available() if device == "auto" else str(device).startswith("cuda")
    if gpu:
        return HYPERPARAMS / "robokoop.yml", "a GPU is available: the paper's configuration"
    return HYPERPARAMS / "robokoop_cpu.yml", "no GPU: the CPU profile"


def convert_robokoop_params(params: dict[str, Any]) -> dict[str, Any]:
    """Trial parameters -> RoboKoop keyword arguments (also used by the zoo to reload a trial).

    :param params: an Optuna trial's parameters.
    """
    params = dict(params)
    mu_init, omega_init = params.pop("init_strategy").split("-")
    policy_kwargs = dict(_STATE["policy_kwargs"] or {})
    policy_kwargs.update(lqr_horizon=params.pop("lqr_horizon"), mu_init=mu_init, omega_init=omega_init)
    return {**params, "policy_kwargs": policy_kwargs}


def sample_robokoop_params(trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """Optuna search space: learning rate, critic and encoder tau, Koopman horizon and fit
    coefficient, LQR horizon and the eigenvalue initialisation strategy.

    :param trial: the Optuna trial.
    :param n_actions: the action's dimension, as the zoo passes it.
    :param n_envs: the number of envs, as the zoo passes it.
    :param additional_args: the zoo's further arguments, as it passes them.
    """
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
    original, original_init = manager_class._preprocess_hyperparams, manager_class.__init__

    def __init__(self, *args, **kwargs):
        original_init(self, *args, **kwargs)
        if self.algo == "robokoop" and not kwargs.get("config"):
            path, why = default_config(kwargs.get("device", "auto"))
            self.config = str(path)
            print(f"RoboKoop: no -conf given, using the bundled {path.name} ({why})")

    def _preprocess_hyperparams(self, hyperparams):
        out = original(self, hyperparams)
        if self._eval_env_kwargs_args is None:
            self.eval_env_kwargs = self.env_kwargs  # the YAML env_kwargs reach the eval env too
        _STATE["policy_kwargs"] = out[0].get("policy_kwargs", {})
        return out

    manager_class.__init__ = __init__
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


def use_atomic_checkpoints(save_path: str, save_freq: int) -> None:
    """Make the zoo's training checkpoint atomically to ``save_path`` and resume from it.

    The experiment manager gets an :class:`~sb3_robokoop.callbacks.AtomicCheckpointCallback`
    (every ``save_freq`` environment steps, and at the end). When ``save_path`` already holds a
    checkpoint, the model the zoo built is replaced by the checkpointed one, with its replay
    buffer and training state restored into the zoo's environment, and training continues to
    the requested ``n_timesteps`` (counted from the run's start, not from the resume). Logs
    and the final model of the resumed part go to a new zoo log folder, as for any zoo run.

    The callbacks of a resumed part count their steps from the run's start too, so the
    evaluations, checkpoints and logs fall on the same steps as in a run never interrupted,
    wherever the checkpoint it resumed from lies between two evaluations. The checkpoints hold
    the evaluation environment as well, so those evaluations also play the same episodes.

    :param save_path: the checkpoint folder.
    :param save_freq: agent steps between checkpoints.
    """
    from rl_zoo3.exp_manager import ExperimentManager
    from rl_zoo3.utils import ALGOS
    from stable_baselines3.common.callbacks import EvalCallback

    from sb3_robokoop.callbacks import AtomicCheckpointCallback, load_latest_checkpoint
    from sb3_robokoop.validation import check_int

    save_freq = check_int("checkpoint_freq", save_freq)
    create_callbacks, setup_experiment, learn = (ExperimentManager.create_callbacks, ExperimentManager.setup_experiment,
                                                 ExperimentManager.learn)

    def evaluation_env(self):
        return next((callback.eval_env for callback in self.callbacks if isinstance(callback, EvalCallback)), None)

    def create_with_checkpoints(self) -> None:
        create_callbacks(self)
        self.callbacks.append(AtomicCheckpointCallback(max(save_freq // self.n_envs, 1), save_path,
                                                       evaluation_env=evaluation_env(self)))

    def setup_or_resume(self):
        result = setup_experiment(self)
        if result is None or not os.path.exists(os.path.join(save_path, "latest.json")):
            return result
        model, saved_hyperparams = result
        resumed = load_latest_checkpoint(save_path, ALGOS[self.algo], env=model.get_env(), evaluation_env=evaluation_env(self),
                                         device=self.device, tensorboard_log=self.tensorboard_log, verbose=self.verbose)
        print(f"Resuming from {resumed.num_timesteps} steps ({save_path})")
        return resumed, saved_hyperparams

    def learn_the_rest(self, model) -> None:
        if model.num_timesteps == 0:
            return learn(self, model)
        kwargs = {"log_interval": self.log_interval} if self.log_interval > -1 else {}
        for callback in self.callbacks:  # EvalCallback and the zoo's others act where n_calls is a multiple of their period
            callback.n_calls = model.num_timesteps // self.n_envs
        try:
            model.learn(max(self.n_timesteps - model.num_timesteps, 0), callback=self.callbacks, reset_num_timesteps=False,
                        **kwargs)
        finally:
            if self.callbacks:
                self.callbacks[0].on_training_end()  # the progress bar's clean-up, as the zoo does

    ExperimentManager.create_callbacks = create_with_checkpoints
    ExperimentManager.setup_experiment = setup_or_resume
    ExperimentManager.learn = learn_the_rest
