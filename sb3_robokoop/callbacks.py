"""Callbacks: RoboKoop's auxiliary losses, and eigenspectrum logging.

``AuxiliaryLossCallback`` holds the configuration of the two auxiliary losses (paper
section "Proposed Model" a): the contrastive InfoNCE L_cst and the tau-step latent
prediction loss L_pred. ``RoboKoop.learn`` installs one with the algorithm's coefficients
unless one is passed (for example from a zoo YAML ``callback:`` entry); the algorithm's
gradient step asks it for the losses on the encodings it has already computed, so no
image is encoded twice.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback


class AuxiliaryLossCallback(BaseCallback):
    """Contrastive and latent-prediction losses for RoboKoop's encoder and Koopman dynamics.

    :param contrastive_coef: weight of L_cst (0 switches it off: the prediction-only ablation).
    :param prediction_coef: weight of L_pred, the paper's Koopman fit coefficient (0 switches
        it off: the contrastive-only ablation). ``None`` takes the algorithm's ``koopman_coef``.
    """

    def __init__(self, contrastive_coef: float = 1.0, prediction_coef: float | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        for name, value in (("contrastive_coef", contrastive_coef), ("prediction_coef", prediction_coef)):
            if value is not None and not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        self.contrastive_coef = contrastive_coef
        self.prediction_coef = prediction_coef

    def _init_callback(self) -> None:
        if self.prediction_coef is None:
            self.prediction_coef = float(getattr(self.model, "koopman_coef", 0.1))

    def _on_step(self) -> bool:
        return True

    def losses(self, policy: Any, latents: th.Tensor, positives: th.Tensor, actions: th.Tensor, targets: th.Tensor,
               mask: th.Tensor) -> dict[str, th.Tensor]:
        """The weighted auxiliary losses on shared encodings.

        :param latents: query encodings z_t (B, 2n), with gradient.
        :param positives: key encodings of a second crop of o_t (B, 2n).
        :param actions: u_t .. u_{t+H-1} (B, H, m).
        :param targets: key encodings of o_{t+1} .. o_{t+H} (B, H, 2n).
        :param mask: (B, H), 1 where o_{t+k} lies in the same episode.
        """
        out: dict[str, th.Tensor] = {}
        if self.contrastive_coef:
            out["contrastive_loss"] = self.contrastive_coef * policy.contrastive.loss(latents, positives)
        if self.prediction_coef:
            predicted = policy.actor.dynamics.rollout(latents.float(), actions)
            error = ((predicted - targets.float()) ** 2).mean(dim=-1)
            out["prediction_loss"] = self.prediction_coef * (error * mask).sum() / mask.sum().clamp(min=1.0)
        return out


class EigenspectrumCallback(BaseCallback):
    """Logs a picture of the learned discrete eigenvalues in the complex plane every ``log_freq`` steps.

    The picture goes to TensorBoard (``koopman/eigenvalues``) when a TensorBoard logger is
    configured, and to ``save_path/eigenvalues_<step>.png`` when ``save_path`` is given.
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
                import os

                os.makedirs(self.save_path, exist_ok=True)
                figure.savefig(os.path.join(self.save_path, f"eigenvalues_{self.num_timesteps}.png"), dpi=100)
            import matplotlib.pyplot as plt

            plt.close(figure)
        return True
