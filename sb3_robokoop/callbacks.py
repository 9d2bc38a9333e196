"""Callbacks: RoboKoop's auxiliary losses, and eigenspectrum logging.

``AuxiliaryLossCallback`` holds the configuration of the two auxiliary losses (paper
section "Proposed Model" a): the contrastive InfoNCE L_cst and the tau-step latent
prediction loss L_pred. ``RoboKoop.learn`` installs one with the algorithm's coefficients
unless one is passed (for example from a zoo YAML ``callback:`` entry); the algorithm's
gradient step asks it for the losses on the encodings it has already computed, so no
image is encoded twice.
"""

from __future__ import annotations

import json
import os
import pickle
from typing import Any

import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_robokoop.training_state import capture_env_state, capture_training_state, restore_env_state, restore_training_state
from sb3_robokoop.validation import check_int, check_non_negative


class AuxiliaryLossCallback(BaseCallback):
    """Contrastive and latent-prediction losses for RoboKoop's encoder and Koopman dynamics.

    :param contrastive_coef: weight of L_cst (0 switches it off: the prediction-only ablation).
    :param prediction_coef: weight of L_pred, the paper's Koopman fit coefficient (0 switches
        it off: the contrastive-only ablation). ``None`` takes the algorithm's ``koopman_coef``.

    :param verbose: verbosity, as in SB3's callbacks.
    """

    def __init__(self, contrastive_coef: float = 1.0, prediction_coef: float | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.contrastive_coef = check_non_negative("contrastive_coef", contrastive_coef)
        self.prediction_coef = None if prediction_coef is None else check_non_negative("prediction_coef", prediction_coef)

    def _init_callback(self) -> None:
        if self.prediction_coef is None:
            self.prediction_coef = float(getattr(self.model, "koopman_coef", 0.1))

    def _on_step(self) -> bool:
        return True

    def losses(self, policy: Any, latents: th.Tensor, positives: th.Tensor, actions: th.Tensor, targets: th.Tensor,
               mask: th.Tensor, prediction_inputs: th.Tensor | None = None, self_predictive_inputs: th.Tensor | None = None,
               self_predictive_targets: th.Tensor | None = None,
               self_predictive_start_target: th.Tensor | None = None) -> dict[str, th.Tensor]:
        """The weighted auxiliary losses on shared encodings.

        :param latents: query encodings z_t (B, 2n), with gradient.
        :param prediction_inputs: the z_t the prediction starts from (P, 2n); default the first P
            ``latents`` (so the prediction loss trains the encoder). With the actor's own head,
            its detached latents: the prediction loss then trains the dynamics only (To-KPM).
        :param positives: key encodings of a second crop of o_t (B, 2n).
        :param actions: u_t .. u_{t+H-1} of the first P samples (P, H, m).
        :param targets: key encodings of o_{t+1} .. o_{t+H} of the first P samples (P, H, 2n).
        :param mask: (P, H), 1 where o_{t+k} lies in the same episode.
        :param self_predictive_inputs: y_t (P, 2n) with gradient into the encoder, and
        :param self_predictive_targets: the EMA head's y~_{t+1..t+H} (P, H, 2n): given (with the policy's
            ``self_predictive`` on), the SPR-form loss ``self_predictive_loss`` is added, unweighted (it has an
            Adam of its own, which a weight would only rescale).
        :param self_predictive_start_target: the EMA head's y~_t (P, 2n), which the loss's ``"change"`` target
            takes each target's change from.

        :param policy: the ``RoboKoopPolicy`` whose contrastive head, dynamics and self-predictive head the losses
            use.
        """
        out: dict[str, th.Tensor] = {}
        if self.contrastive_coef:
            out["contrastive_loss"] = self.contrastive_coef * policy.contrastive.loss(latents, positives)
        if self.prediction_coef:
            start = latents[: targets.shape[0]] if prediction_inputs is None else prediction_inputs
            predicted = policy.actor.dynamics.rollout(start.float(), actions)
            error = ((predicted - targets.float()) ** 2).mean(dim=-1)
            out["prediction_loss"] = self.prediction_coef * (error * mask).sum() / mask.sum().clamp(min=1.0)
        if self_predictive_inputs is not None and policy.self_predictive is not None:
            rollout = policy.self_predictive.rollout(self_predictive_inputs, actions, policy.actor.dynamics)
            out["self_predictive_loss"] = policy.self_predictive.loss(rollout, self_predictive_targets, mask,
                                                                      start=self_predictive_inputs,
                                                                      start_target=self_predictive_start_target)
        return out


class EigenspectrumCallback(BaseCallback):
    """Logs a picture of the learned discrete eigenvalues in the complex plane every ``log_freq`` steps.

    The picture goes to TensorBoard (``koopman/eigenvalues``) when a TensorBoard logger is
    configured, and to ``save_path/eigenvalues_<step>.png`` when ``save_path`` is given.

    :param log_freq: environment steps between two pictures.
    :param save_path: folder where each picture is also saved as PNG (None: TensorBoard only).
    :param verbose: verbosity, as in SB3's callbacks.
    """

    def __init__(self, log_freq: int = 10_000, save_path: str | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        if log_freq <= 0:
            raise ValueError(f"log_freq must be a positive integer, got {log_freq!r}")
        self.log_freq, self.save_path = log_freq, save_path

    def _on_step(self) -> bool:
        if self.n_calls % self.log_freq == 0:
            from stable_baselines3.common.logger import Figure

            from sb3_robokoop.plots import eigenvalue_figure

            figure = eigenvalue_figure({type(self.model).__name__: self.model.policy.actor.dynamics.discrete_eigenvalues()},
                                       title=f"step {self.num_timesteps}")
            self.logger.record("koopman/eigenvalues", Figure(figure, close=False), exclude=("stdout", "log", "json", "csv"))
            if self.save_path is not None:
                os.makedirs(self.save_path, exist_ok=True)
                figure.savefig(os.path.join(self.save_path, f"eigenvalues_{self.num_timesteps}.png"), dpi=100)
            import matplotlib.pyplot as plt

            plt.close(figure)
        return True


class AtomicCheckpointCallback(BaseCallback):
    """Checkpoint everything a run needs to continue exactly, every ``save_freq`` steps.

    The steps are counted from the run's start (the model's ``num_timesteps``), so a fresh
    callback on a resumed model checkpoints on the same steps as a run never interrupted.

    A checkpoint is the model zip (parameters, optimiser states, entropy coefficient, step
    counters), the replay buffer, and the training state of
    :func:`sb3_robokoop.training_state.capture_training_state` (random generators, the
    episode in progress). It is taken once the gradient steps of the due environment step
    are done (at the start of the next rollout, or at the end of training), so a run resumed
    from it continues with the very next environment step.

    Each checkpoint is written under new names (``step_<n>.zip``,
    ``step_<n>_replay_buffer.pkl``, ``step_<n>_state.pkl``), then ``latest.json`` is
    replaced atomically (``os.replace``) to point at it, and older checkpoints are removed.
    A crash at any moment leaves ``latest.json`` naming a complete checkpoint. Resume with
    :func:`load_latest_checkpoint` or ``zoo_scripts/resume.py``.

    With ``evaluation_env``, the training state also holds that environment (its episode generator), which
    :func:`load_latest_checkpoint` puts back: the evaluations after a resume then play the episodes that a run never
    interrupted plays, not the first ones of a freshly seeded environment.

    :param save_freq: environment steps (per env) between checkpoints.
    :param save_path: folder of the checkpoints.
    :param keep: how many complete checkpoints to keep.
    :param save_at_end: also checkpoint when ``learn`` ends, so re-running a finished run trains nothing.
    :param verbose: verbosity, as in SB3's callbacks.
    :param evaluation_env: the environment an ``EvalCallback`` evaluates in, to checkpoint too (None: not kept).
    """

    def __init__(self, save_freq: int, save_path: str, keep: int = 1, save_at_end: bool = True, verbose: int = 0,
                 evaluation_env: VecEnv | None = None) -> None:
        super().__init__(verbose)
        save_freq, keep = check_int("save_freq", save_freq), check_int("keep", keep)
        self.save_freq, self.save_path, self.keep, self.save_at_end = save_freq, save_path, keep, bool(save_at_end)
        self.evaluation_env = evaluation_env
        self._due = False

    def _on_step(self) -> bool:
        if (self.num_timesteps // self.model.n_envs) % self.save_freq == 0:
            self._due = True
        return True

    def _on_rollout_start(self) -> None:
        if self._due:
            self.save_checkpoint()

    def _on_training_end(self) -> None:
        if self._due or self.save_at_end:
            self.save_checkpoint()

    def save_checkpoint(self) -> str:
        """Write the model, replay buffer and training state now, then the manifest that names them; returns the model's path."""
        self._due = False
        os.makedirs(self.save_path, exist_ok=True)
        step = self.model.num_timesteps
        files = {"model": f"step_{step}.zip", "replay_buffer": f"step_{step}_replay_buffer.pkl",
                 "training_state": f"step_{step}_state.pkl"}
        manifest = os.path.join(self.save_path, "latest.json")
        latest = _read_manifest(manifest)
        if latest.get("num_timesteps") == step:  # never rewrite the files the manifest points at
            return os.path.join(self.save_path, files["model"])
        self.model.save(os.path.join(self.save_path, files["model"]))
        if getattr(self.model, "replay_buffer", None) is not None:
            self.model.save_replay_buffer(os.path.join(self.save_path, files["replay_buffer"]))
        state = capture_training_state(self.model)
        if self.evaluation_env is not None:
            state["evaluation_env"] = capture_env_state(self.evaluation_env)
        with open(os.path.join(self.save_path, files["training_state"]), "wb") as f:
            pickle.dump(state, f)
        previous = latest.get("history", [])
        history = [*previous, {**files, "num_timesteps": step}][-self.keep :]
        tmp = manifest + ".tmp"
        with open(tmp, "w") as f:
            json.dump({**history[-1], "history": history}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, manifest)
        kept = {entry[key] for entry in history for key in files if key in entry}
        for entry in previous:
            for name in (entry[key] for key in files if key in entry):
                if name not in kept and os.path.exists(os.path.join(self.save_path, name)):
                    os.remove(os.path.join(self.save_path, name))
        if self.verbose:
            print(f"Checkpoint at {step} steps in {self.save_path}")
        return os.path.join(self.save_path, files["model"])


def _read_manifest(path: str) -> dict[str, Any]:
    if not os.path.exists(path):
        return {}
    with open(path) as f:
        return json.load(f)


def load_latest_checkpoint(save_path: str, algorithm_class: type, env: Any = None, evaluation_env: VecEnv | None = None,
                           **load_kwargs: Any):
    """Load the newest complete checkpoint of ``save_path``, or raise FileNotFoundError.

    The model comes back with its replay buffer and training state (random generators, and
    with ``env`` given, the episode in progress), ready for
    ``model.learn(remaining, reset_num_timesteps=False)`` to continue exactly as the
    interrupted run would have. ``env`` must be built as the original one was.

    :param save_path: the checkpoint folder an ``AtomicCheckpointCallback`` wrote.
    :param algorithm_class: the algorithm to load with (``RoboKoop``, ``SAC``, ...).
    :param env: the environment to attach, as in ``load``.
    :param evaluation_env: an evaluation environment, built as the checkpointed one was, to put the checkpoint's back
        into where it holds one (``AtomicCheckpointCallback(evaluation_env=...)``); left as it is otherwise.
    """
    manifest = _read_manifest(os.path.join(save_path, "latest.json"))
    if not manifest:
        raise FileNotFoundError(f"no checkpoint in {save_path!r} (latest.json is missing)")
    model = algorithm_class.load(os.path.join(save_path, manifest["model"]), env=env, **load_kwargs)
    buffer_path = os.path.join(save_path, manifest["replay_buffer"])
    if os.path.exists(buffer_path):
        model.load_replay_buffer(buffer_path)
    state_path = os.path.join(save_path, manifest.get("training_state", ""))
    if manifest.get("training_state") and os.path.exists(state_path):
        with open(state_path, "rb") as f:
            state = pickle.load(f)
        restore_training_state(model, state)
        if evaluation_env is not None and state.get("evaluation_env") is not None:
            restore_env_state(evaluation_env, state["evaluation_env"])
    return model
