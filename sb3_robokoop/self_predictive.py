"""Self-predictive latent loss in SPR's form: the Koopman rollout trains the encoder without collapse.

The paper's latent prediction ("next latent prediction loss for regularising the Koopman embedding")
only shapes the embedding if its gradient reaches the encoder. A plain squared error between the
rolled-out latent and the same network's encoding of later frames is minimised by a constant latent.
SPR (Schwarzer et al., 2021) and KSL avoid that with three pieces, all kept here:

- targets from a momentum (EMA) copy of the encoder and of the latent head, with no gradient
  (the key encoder is already the encoder's EMA; ``target_head`` is the actor head's);
- a projection ``g`` and a predictor ``q`` owned by the loss, with an EMA target projection;
- a normalised error, ``2 - 2 cos``, that a latent's scale cannot shrink, taken after centring each
  step's projections over the batch (as the BatchNorm in BYOL's projector does): the actor's latent on
  pixels varies about 10x less over a batch than its mean, and uncentred, the shared mean made every
  cosine about 1 (a loss of 0.001-0.003 and a trunk gradient 1% of the contrastive one after 250
  updates, seeds 0 and 1); centred, only what differs between samples is to be predicted.

The transition stays the spectral Koopman rollout of the actor's latent (paper, "Proposed Model" b)::

    y_t = head(trunk(o_t))                                    (gradient into the encoder's trunk)
    y_hat_{t+k} = lambda_bar^k y_t + sum_{s<k} lambda_bar^(k-1-s) L_bar u_{t+s}
    y~_{t+k} = target_head(key_trunk(o_{t+k}))                (no gradient)
    L_spr = mean_k [ 2 - 2 cos( c(q(g(y_hat_{t+k}))), c(g~(y~_{t+k})) ) ],   c(x) = x - mean over the batch

With ``target="change"`` each side predicts the latent's change from o_t instead of the latent itself::

    L_spr = mean_k [ 2 - 2 cos( c(q(g(y_hat_{t+k})) - q(g(y_t))), c(g~(y~_{t+k}) - g~(y~_t)) ) ]

with y~_t the EMA head's latent of the key encoder's crop of o_t. What is constant within an episode but
differs between episodes (reacher's target, a background) is the easiest thing to predict in the latent form,
and there the loss pulled reacher's encoder toward it (docs/diagnostics.md); in the change form it cancels on
both sides and earns nothing, so only what moves is to be predicted. ``g``, ``q`` and ``g~`` are affine, so
their biases cancel in each difference.

With ``transition`` given (the policy's ``self_predictive_transition="mlp"``) the rollout is SPR's own instead: a
residual MLP transition owned by the loss (``sb3_robokoop.transition.MlpTransition``) and trained by L_spr alone, as in
SPR, while L_pred keeps fitting the Koopman dynamics the LQR plans with::

    y_hat_{t+k+1} = y_hat_{t+k} + f([y_hat_{t+k}; u_{t+k}]),   y_hat_t = y_t

The encoder then learns to be predictable by a model that is not held linear, and the linear model is fitted to that
encoder's latent, rather than the encoder being pulled toward what the linear model can already roll out.

L_spr steps the encoder, ``g`` and ``q`` (and its own transition) through an Adam of its own (the policy's
``self_predictive_optimizer``), so its step is not drowned by the contrastive gradient it would
otherwise share an Adam with. The dynamics and the actor's head keep their own losses: L_pred's squared
error fits the dynamics in the latent the LQR acts on, and the actor loss trains the head.
"""

from __future__ import annotations

import copy

import torch as th
import torch.nn.functional as F
from torch import nn

#: Width of the projection and predictor (SPR projects to a few hundred units before its cosine).
PROJECTION_DIM = 256
#: What the loss predicts: ``"latent"``, y_{t+k} itself (SPR's form); ``"change"``, y_{t+k} - y_t.
TARGETS = ("latent", "change")
#: What rolls y_t forward: ``"dynamics"``, the policy's dynamics that L_pred fits; ``"mlp"``, a transition of the loss's own.
TRANSITIONS = ("dynamics", "mlp")


class SelfPredictiveHead(nn.Module):
    """The projection, predictor and EMA targets of the SPR-form loss on a latent of ``latent_dim`` reals.

    :param head: the actor's latent head (Linear + LayerNorm on the trunk); its EMA copy encodes the targets.
    :param latent_dim: size of the latent the Koopman dynamics roll out (2n).
    :param projection_dim: output size of the projection and the predictor.
    :param target: one of ``TARGETS``: predict the later latents (``"latent"``) or their change from y_t (``"change"``).
    :param transition: the loss's own latent transition (a module with ``rollout(y0, actions)``), trained with the
        projection and predictor; None (default): the rollout is the policy's dynamics, which L_pred trains.
    """

    def __init__(self, head: nn.Module, latent_dim: int, projection_dim: int = PROJECTION_DIM, target: str = "latent",
                 transition: nn.Module | None = None) -> None:
        super().__init__()
        if target not in TARGETS:
            raise ValueError(f"target must be one of {TARGETS}, got {target!r}")
        self.target = target
        self.transition = transition
        self.projection = nn.Linear(latent_dim, projection_dim)
        self.predictor = nn.Linear(projection_dim, projection_dim)
        self.target_head = copy.deepcopy(head).requires_grad_(False)
        self.target_projection = copy.deepcopy(self.projection).requires_grad_(False)

    def trainable_parameters(self) -> list[nn.Parameter]:
        """What L_spr trains here: the online projection and the predictor, and the loss's own transition where it has one."""
        own = [] if self.transition is None else list(self.transition.parameters())
        return [*self.projection.parameters(), *self.predictor.parameters(), *own]

    def rollout(self, start: th.Tensor, actions: th.Tensor, dynamics: nn.Module) -> th.Tensor:
        """y_hat_{t+1..t+H} (P, H, 2n), rolled out by the loss's own transition where it has one, else by ``dynamics``.

        :param start: y_t (P, 2n), with gradient into the encoder.
        :param actions: u_t .. u_{t+H-1} (P, H, m).
        :param dynamics: the policy's dynamics (which L_pred fits), used where the loss has no transition of its own.
        """
        model = dynamics if self.transition is None else self.transition
        return model.rollout(start.float(), actions)

    def ema_pairs(self, head: nn.Module) -> tuple[list[th.Tensor], list[th.Tensor]]:
        """``(online, target)`` tensors whose targets follow the online side by EMA: the head (with its floating-point
        buffers, such as a ``RunningCentre``'s mean) and the projection.

        :param head: the actor's online head.
        """
        def tensors(module: nn.Module) -> list[th.Tensor]:
            return [*module.parameters(), *(b for b in module.buffers() if b.is_floating_point())]

        online = [*tensors(head), *self.projection.parameters()]
        target = [*tensors(self.target_head), *self.target_projection.parameters()]
        return online, target

    def loss(self, predicted: th.Tensor, target_latents: th.Tensor, mask: th.Tensor, start: th.Tensor | None = None,
             start_target: th.Tensor | None = None) -> th.Tensor:
        """Masked mean of ``2 - 2 cos`` between predicted and target projections, each centred over the batch per step.

        :param predicted: the Koopman rollout y_hat_{t+1..t+H} (P, H, 2n), with gradient.
        :param target_latents: ``target_head`` encodings of o_{t+1..t+H} (P, H, 2n), no gradient.
        :param mask: (P, H), 1 where o_{t+k} lies in the same episode as o_t; a step that only one sample
            reaches is left out.
        :param start: y_t (P, 2n), the rollout's start with gradient, and
        :param start_target: ``target_head``'s encoding of o_t (P, 2n), no gradient: what each side's change is
            taken from with ``target="change"`` (both needed there, unused otherwise).
        """
        if self.target == "change" and (start is None or start_target is None):
            raise ValueError("target='change' needs start (y_t) and start_target (the target head's latent of o_t)")
        mask = mask * (mask.sum(dim=0, keepdim=True) >= 2)  # a step with one sample has nothing to centre on
        online = self.predictor(self.projection(predicted.float()))
        if self.target == "change":
            online = online - self.predictor(self.projection(start.float())).unsqueeze(1)
        online = F.normalize(_centred(online, mask), dim=-1)
        with th.no_grad():
            target = self.target_projection(target_latents.float())
            if self.target == "change":
                target = target - self.target_projection(start_target.float()).unsqueeze(1)
            target = F.normalize(_centred(target, mask), dim=-1)
        error = 2.0 - 2.0 * (online * target).sum(dim=-1)
        return (error * mask).sum() / mask.sum().clamp(min=1.0)


def _centred(x: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """``x`` (P, H, d) less its mean over the samples of each step that lie in the episode (``mask`` (P, H))."""
    weights = mask.unsqueeze(-1)
    mean = (x * weights).sum(dim=0, keepdim=True) / weights.sum(dim=0, keepdim=True).clamp(min=1.0)
    return x - mean
