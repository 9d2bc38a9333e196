"""RoboKoop's policy: a ``SACPolicy`` whose actor mean is an LQR control in the Koopman latent.

Modules, and which losses train them (CURL's routing, not SB3's shared-extractor one):

- ``encoder`` (query; the features extractor of actor and critic): critic, contrastive
  and prediction losses. The actor sees its output detached.
- ``actor.koopman_head`` (only with ``actor_features="own_head"``): the actor's own Linear +
  LayerNorm on the encoder's detached trunk (convolutions), trained by the actor loss; its
  output is then the Koopman latent of the LQR, the prediction loss (which trains only the
  dynamics there) and the goal. CURL's and To-KPM's actor routing.
- ``key_encoder``: EMA of ``encoder`` (``encoder_tau``); encodes contrastive positives,
  next observations for the critic target and the prediction targets, and the goal image.
- ``actor.dynamics`` (spectral or dense Koopman), ``actor.lqr`` (Q, R), ``actor.goal_latent``,
  ``actor.log_std``: the actor loss; the dynamics also by the prediction loss through
  ``koopman_optimizer`` (the paper's Koopman fit lr).
- ``critic`` twin Q networks on ``(z, u)``: the critic loss; ``critic_target``: EMA (``tau``).
- ``contrastive`` (the bilinear W): the contrastive loss.
- ``self_predictive`` (only with ``self_predictive=True``): the projection, predictor and EMA targets of
  the SPR-form latent loss (and its own transition with ``self_predictive_transition="mlp"``), which trains
  the encoder through ``self_predictive_optimizer`` (``sb3_robokoop.self_predictive``).

How the encoder's losses are stepped (``encoder_updates``): ``"per_loss"`` (default) gives the
auxiliary losses their own Adam over the encoder and W (``auxiliary_optimizer``), as CURL's code
does, so Adam scales the contrastive gradient on its own instead of letting the critic's, several
times larger, set the step; ``"joint"`` sums the critic, contrastive and prediction losses and
takes one Adam step (``critic.optimizer``, which then holds W too).
With ``prediction_trains_encoder`` the prediction loss also reaches the encoder, through the actor's
head; per loss, its encoder gradient then gets its own Adam too (an encoder group in
``koopman_optimizer``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
from stable_baselines3.common.policies import BasePolicy, ContinuousCritic
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.sac.policies import SACPolicy
from torch import nn

from sb3_robokoop.augment import multiplicative_noise, random_crop
from sb3_robokoop.encoders import ContrastiveHead, KoopmanCnnEncoder, KoopmanMlpEncoder, latent_head
from sb3_robokoop.initialisation import WEIGHT_INITS, orthogonal_init_
from sb3_robokoop.koopman import DenseKoopman, LQRCost, SpectralKoopman
from sb3_robokoop.self_predictive import TARGETS as SELF_PREDICTIVE_TARGETS
from sb3_robokoop.self_predictive import TRANSITIONS as SELF_PREDICTIVE_TRANSITIONS
from sb3_robokoop.self_predictive import SelfPredictiveHead
from sb3_robokoop.transition import MlpTransition
from sb3_robokoop.validation import check_int, check_non_negative

LOG_STD_BOUNDS = (-10.0, 2.0)
DYNAMICS = ("spectral", "dense", "mlp")
CONTROLLERS = ("lqr", "mlp")
EXPLORATION_STDS = ("constant", "latent")
ACTOR_FEATURES = ("shared", "own_head", "latent_head")
ENCODER_UPDATES = ("joint", "per_loss")


def fused_adam_available(optimizer_class: type[th.optim.Optimizer], device: th.device) -> bool:
    """Whether ``optimizer_class`` (Adam or AdamW) has a fused kernel on ``device`` in this torch.

    Fused Adam updates every parameter of an optimiser in one kernel instead of several per tensor, a sizeable part
    of a CPU gradient step (docs/performance.md). Used unless ``optimizer_kwargs`` say otherwise.

    :param optimizer_class: the optimiser class the policy uses.
    :param device: the device of the parameters.
    """
    if optimizer_class not in (th.optim.Adam, th.optim.AdamW):
        return False
    try:
        optimizer_class([th.zeros(1, device=device, requires_grad=True)], fused=True)
    except (RuntimeError, TypeError, ValueError):
        return False
    return True


class LQRActor(BasePolicy):
    """Squashed Gaussian actor whose mean is the finite-horizon LQR control ``u = -K z + k``.

    The gains come from the learned discrete dynamics (A, B), Q, R and the goal latent,
    solved once per call and applied to the whole batch. ``controller="mlp"`` replaces the
    LQR mean by a CURL-style MLP head (the contrastive-only ablation), everything else equal.
    ``koopman_head`` (a module, or None): the actor's own head on the detached encoder
    trunk (``head_input="trunk"``) or on the encoder's detached latent (``"latent"``); its
    output, not the encoder's, is then the latent z of the LQR. ``exploration_std``: ``"constant"``, one learnable
    log-std per action dimension; ``"latent"``, ``log sigma(z) = W_s z + b_s``, a linear map of the actor's latent
    (CURL's and SB3's actors output a state-dependent log-std), zero-initialised to start at ``log_std_init``.

    :param observation_space: the observation space, as in SB3's ``Actor``.
    :param action_space: the bounded ``Box`` of actions.
    :param features_extractor: the encoder whose latent the actor reads.
    :param goal_encoder: the encoder of the goal image (the key encoder).
    :param dynamics: the latent dynamics (``SpectralKoopman``, ``DenseKoopman`` or ``MlpTransition``).
    :param lqr: the learnable costs Q and R and the horizon.
    :param log_std_init: the initial log standard deviation of the exploration noise.
    :param controller: ``"lqr"`` (the mean is the LQR control) or ``"mlp"`` (an MLP mean, the contrastive-only arm).
    :param hidden_dim: the width of the MLP mean's two hidden layers (``controller="mlp"``).
    :param normalize_images: divide uint8 frames by 255, as in SB3.
    :param koopman_head: the actor's own head on the trunk (``actor_features="own_head"``), or None to read the
        encoder's latent.
    :param head_input: what the head reads: ``"trunk"`` (the convolutional features) or ``"latent"``.
    :param exploration_std: ``"constant"`` (a learned state-independent std) or ``"latent"`` (a linear function of
        the latent).
    :param feedforward_control: add a learned feedforward control ``u_ff`` (m,) to the LQR's, ``u = -K z + k + u_ff``
        (``controller="lqr"`` only).
    """

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Box, features_extractor: BaseFeaturesExtractor,
                 goal_encoder: BaseFeaturesExtractor, dynamics: nn.Module, lqr: LQRCost, log_std_init: float = -1.0,
                 controller: str = "lqr", hidden_dim: int = 1024, normalize_images: bool = True,
                 koopman_head: nn.Module | None = None, head_input: str = "trunk", exploration_std: str = "constant",
                 feedforward_control: bool = False) -> None:
        super().__init__(observation_space, action_space, features_extractor=features_extractor,
                         normalize_images=normalize_images, squash_output=True)
        action_dim = int(np.prod(action_space.shape))
        features_dim = features_extractor.features_dim
        self.goal_encoder, self.dynamics, self.lqr, self.controller = goal_encoder, dynamics, lqr, controller
        self.koopman_head, self.head_input = koopman_head, head_input
        self.exploration_std = exploration_std
        if exploration_std == "latent":
            self.log_std, self.log_std_layer = None, nn.Linear(features_dim, action_dim)
            nn.init.zeros_(self.log_std_layer.weight)
            nn.init.constant_(self.log_std_layer.bias, float(log_std_init))
        else:
            self.log_std, self.log_std_layer = nn.Parameter(th.full((action_dim,), float(log_std_init))), None
        self.goal_latent = nn.Parameter(th.zeros(features_dim))
        self.feedforward = nn.Parameter(th.zeros(action_dim)) if feedforward_control else None
        self.register_buffer("goal_observation", th.zeros(observation_space.shape, dtype=th.float32))
        self.register_buffer("has_goal_observation", th.tensor(False))
        self.mlp_head = nn.Sequential(*create_mlp(features_dim, action_dim, [hidden_dim, hidden_dim])) if controller == "mlp" else None
        self.action_dist = SquashedDiagGaussianDistribution(action_dim)
        self.log_std_init = log_std_init
        self._gains_cache: tuple[tuple[tuple, th.Tensor], tuple[th.Tensor, th.Tensor]] | None = None  # ((key, goal), gains)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(log_std_init=self.log_std_init, controller=self.controller, exploration_std=self.exploration_std,
                    feedforward_control=self.feedforward is not None)
        return data

    def set_goal_observation(self, observation: np.ndarray) -> None:
        """Use the key encoding of ``observation`` (laid out like an env observation) as the LQR goal.

        :param observation: the goal laid out like an observation (stacked, channel-first).
        """
        self.goal_observation.copy_(th.as_tensor(observation, dtype=th.float32))
        self.has_goal_observation.fill_(True)

    def clear_goal_observation(self) -> None:
        """Forget the goal image: the learnable latent is the goal again."""
        self.has_goal_observation.fill_(False)

    def koopman_latent(self, encoder: BaseFeaturesExtractor, observations: th.Tensor) -> th.Tensor:
        """The latent z the LQR acts on for preprocessed observations: the encoder's, or the own head's on its
        detached trunk or latent.

        :param encoder: the encoder to read (the online one, or the key encoder for targets).
        :param observations: preprocessed observations.
        """
        if self.koopman_head is None:
            return encoder(observations)
        if self.head_input == "latent":
            return self.koopman_head(encoder(observations).detach())
        return self.koopman_head(encoder.trunk(observations).detach())

    def goal(self) -> th.Tensor:
        """z_ref: the key encoder's encoding of the goal image if the env gave one, else the learnable latent."""
        if bool(self.has_goal_observation):
            with th.no_grad():
                obs = preprocess_obs(self.goal_observation.unsqueeze(0), self.observation_space, self.normalize_images)
                return self.koopman_latent(self.goal_encoder, obs)[0].float()
        return self.goal_latent

    def closed_loop(self) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """``(A dense, B, K)`` of the current LQR, for diagnostics such as the spectral radius of A - B K."""
        with th.no_grad():
            a_op, b = self.dynamics.linear_system()
            gain, _ = self.lqr.gains(a_op, b, self.goal())
            return a_op.dense().detach(), b.detach(), gain.detach()  # B may be the dense model's parameter itself

    def lqr_gains(self, goal: th.Tensor | None = None) -> tuple[th.Tensor, th.Tensor] | None:
        """``(K_0, k_0)`` of the current dynamics, Q, R and goal (None for the MLP controller).

        Solved once and shared by every latent of a batch. ``goal`` lets a gradient step
        encode the goal image once for its critic target and its actor loss. Without grad
        the Riccati solution is reused while the dynamics, Q, R and the goal latent's value
        are unchanged (see ``_gains_key``): the critic target of a step takes the gains that
        ``predict`` solved for the environment step just before it.

        :param goal: the goal latent, when the caller has encoded it already.
        """
        if self.mlp_head is not None:
            return None
        cacheable = not th.is_grad_enabled()
        goal = self.goal() if goal is None else goal
        if cacheable and self._gains_cache is not None:
            (versions, cached_goal), gains = self._gains_cache
            if versions == self._gains_key() and th.equal(cached_goal, goal):
                return gains
        with th.autocast(device_type=self.goal_latent.device.type, enabled=False):
            a_op, b = self.dynamics.linear_system()
            gains = self.lqr.gains(a_op, b, goal)
        if cacheable:
            self._gains_cache = ((self._gains_key(), goal.detach().clone()), gains)
        return gains

    def _gains_key(self) -> tuple:
        """Identity and in-place version of the dynamics' and costs' tensors (optimiser steps and loads bump them).

        The goal is compared by value instead: the goal encoder is the key encoder, which moves by an EMA
        (``soft_update``) or by whoever writes it, possibly through ``.data`` (SB3's ``polyak_update``), which
        leaves the parameters' versions as they were.
        """
        tensors = [*self.dynamics.parameters(), *self.dynamics.buffers(), *self.lqr.parameters()]
        return tuple((id(t), t._version) for t in tensors)

    def mean_from_features(self, features: th.Tensor, gains: tuple[th.Tensor, th.Tensor] | None = None) -> th.Tensor:
        """The pre-tanh mean action for latents (B, 2n): ``-K_0 z + k_0`` (``+ u_ff`` with a feedforward control), or
        the MLP head.

        :param features: the latents (B, 2n).
        :param gains: ``lqr_gains()``'s result, when the caller has solved it already.
        """
        if self.mlp_head is not None:
            return self.mlp_head(features.float())
        gain, offset = gains if gains is not None else self.lqr_gains()
        mean = offset - features.float() @ gain.transpose(0, 1)
        return mean if self.feedforward is None else mean + self.feedforward

    def log_std_from_features(self, features: th.Tensor) -> th.Tensor:
        """The exploration log-std for latents (B, 2n), clamped to ``LOG_STD_BOUNDS``: (B, m).

        :param features: the latents (B, 2n).
        """
        if self.log_std_layer is not None:
            return self.log_std_layer(features.float()).clamp(*LOG_STD_BOUNDS)
        return self.log_std.clamp(*LOG_STD_BOUNDS).expand(features.shape[0], -1)

    def action_from_features(self, features: th.Tensor, deterministic: bool = False) -> th.Tensor:
        """The squashed action for latents: the mean, or a sample of the Gaussian around it.

        :param features: the latents (B, 2n).
        :param deterministic: return the mean's tanh instead of a sample.
        """
        mean = self.mean_from_features(features)
        return self.action_dist.actions_from_params(mean, self.log_std_from_features(features), deterministic=deterministic)

    def action_log_prob_from_features(self, features: th.Tensor, gains: tuple[th.Tensor, th.Tensor] | None = None
                                      ) -> tuple[th.Tensor, th.Tensor]:
        """A squashed sample for latents and its log-probability (SAC's actor loss).

        :param features: the latents (B, 2n).
        :param gains: ``lqr_gains()``'s result, when the caller has solved it already.
        """
        mean = self.mean_from_features(features, gains)
        return self.action_dist.log_prob_from_params(mean, self.log_std_from_features(features))

    def action_from_noise(self, obs: PyTorchObs, noise: th.Tensor) -> th.Tensor:
        """``tanh(mu + sigma * noise)`` for observations and given standard-normal noise (B, m): the policy's
        sample with the noise supplied, for colored exploration (``RoboKoop(exploration_noise_color=...)``).

        :param obs: observations, as for ``forward``.
        :param noise: the standard-normal noise, one row per observation.
        """
        latent = self._latent(obs)
        mean = self.mean_from_features(latent)
        return th.tanh(mean + self.log_std_from_features(latent).exp() * noise)

    def _latent(self, obs: PyTorchObs) -> th.Tensor:
        return self.koopman_latent(self.features_extractor, preprocess_obs(obs, self.observation_space, self.normalize_images))

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        """The squashed action for observations, as SB3's ``Actor.forward``.

        :param obs: preprocessed observations.
        :param deterministic: return the mean's tanh instead of a sample.
        """
        return self.action_from_features(self._latent(obs), deterministic)

    def action_log_prob(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        """A squashed sample for observations and its log-probability, as SB3's ``Actor.action_log_prob``.

        :param obs: preprocessed observations.
        """
        return self.action_log_prob_from_features(self._latent(obs))

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self(observation, deterministic)

    def reset_noise(self, batch_size: int = 1) -> None:
        """No state-dependent exploration: nothing to resample.

        :param batch_size: unused; accepted for SB3's interface.
        """


class RoboKoopCritic(ContinuousCritic):
    """Twin Q networks on the real view of the latent and the action, callable on precomputed latents."""

    def q_parameters(self) -> list[nn.Parameter]:
        """Parameters of the Q networks only (not of the shared encoder)."""
        return [p for q_net in self.q_networks for p in q_net.parameters()]

    def q_values(self, features: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        """Each Q network's value of (latent, action) pairs.

        :param features: the latents (B, 2n).
        :param actions: the actions (B, m).
        """
        qvalue_input = th.cat([features.float(), actions.float()], dim=1)  # autocast, where on, casts it for the Linear
        return tuple(q_net(qvalue_input).float() for q_net in self.q_networks)


def _check_self_predictive_options(self_predictive: bool, head: bool, target: str, transition: str,
                                   encoder_lr_scale: float, actor_features: str, encoder_updates: str) -> None:
    """Refuse SPR-form loss options that need ``self_predictive=True``, and that loss without an actor head or per-loss steps."""
    check_non_negative("self_predictive_encoder_lr_scale", encoder_lr_scale)
    if encoder_lr_scale != 1.0 and not self_predictive:
        raise ValueError(f"self_predictive_encoder_lr_scale={encoder_lr_scale!r} needs self_predictive=True (it sets how far "
                         "that loss steps the encoder)")
    if head and not self_predictive:
        raise ValueError("self_predictive_head=True needs self_predictive=True (it lets that loss train the actor's head)")
    if target != "latent" and not self_predictive:
        raise ValueError(f"self_predictive_target={target!r} needs self_predictive=True (it chooses what that loss predicts)")
    if transition != "dynamics" and not self_predictive:
        raise ValueError(f"self_predictive_transition={transition!r} needs self_predictive=True (it chooses what rolls "
                         "that loss's latent forward)")
    if self_predictive and (actor_features == "shared" or encoder_updates != "per_loss"):
        raise ValueError("self_predictive=True needs an actor head (actor_features 'own_head' or 'latent_head') and "
                         f"encoder_updates='per_loss'; got actor_features={actor_features!r}, "
                         f"encoder_updates={encoder_updates!r}")


class RoboKoopPolicy(SACPolicy):
    """RoboKoop policy (see the module docstring for what trains what).

    :param net_arch: hidden layers of the Q networks (default [1024, 1024]; paper: hidden 1024).
    :param features_extractor_kwargs: encoder options, e.g. ``features_dim`` (2n, default 256 =
        128 complex modes), ``crop_size`` (84), ``frame_stack`` (3), ``num_layers`` (4),
        ``num_filters`` (32), ``channels_last``, ``conv_strides`` (2, then 1s).
    :param dynamics: ``"spectral"`` (RoboKoop), ``"dense"`` (To-KPM-like dense A, B) or ``"mlp"`` (SPR's kind of
        nonlinear transition, ``sb3_robokoop.transition``; needs ``controller="mlp"``: it has no linear system for
        the LQR).
    :param mu_init: ``"constant"`` or ``"learnable"`` real parts (spectral only).
    :param omega_init: ``"increasing"`` or ``"random"`` frequencies (spectral only).
    :param dt_init: initial zero-order-hold step (default 1/n).
    :param dt_range: dt stays within [dt_init / dt_range, dt_init * dt_range] (default 2).
    :param control: ``"continuous"`` or ``"per_step"`` scale of the control embedding (spectral
        only; see ``SpectralKoopman``).
    :param control_bound: the half-width of the control embedding's uniform init (spectral only; None: the rule of
        ``control``, see ``SpectralKoopman``).
    :param lqr_horizon: T of the finite-horizon LQR (default 5).
    :param q_init: initial diagonal of Q.
    :param r_init: initial diagonal of R.
    :param log_std_init: initial log standard deviation of the exploration noise.
    :param controller: ``"lqr"`` (RoboKoop) or ``"mlp"`` (contrastive-only ablation).
    :param actor_features: ``"own_head"`` (default): the LQR acts on the actor's own Linear +
        LayerNorm over the detached encoder trunk, trained by the actor loss (CURL's and
        To-KPM's routing; chosen on the state ladder, docs/choices.md); ``"shared"``: on the encoder's
        latent, detached (the actor shapes no features);
        ``"latent_head"``: the actor's own Linear + LayerNorm over the encoder's detached latent
        (2n inputs instead of the trunk's: the critic-shaped latent re-mapped for linear control, at a
        small part of the head's cost).
    :param actor_head_arch: widths of ReLU hidden layers in the actor's own head, before its Linear + LayerNorm
        (default none: CURL's and To-KPM's head). The LQR's mean ``-K y + k`` is linear in the head's latent y, so
        with no hidden layer the policy is a linear map of the trunk features up to the LayerNorm; hidden layers let
        the actor loss learn a nonlinear lift for the LQR to act on. Needs an actor head.
    :param actor_head_centring: the actor's own head centres its input on the batch's mean first (a running mean
        for one frame and in eval mode; ``sb3_robokoop.encoders.RunningCentre``): the trunk's ReLU features share a
        mean that the head's linear layer maps to one vector for every frame, which before the LayerNorm outweighs the
        frames' differences (``diagnostics/actor_head_constant_share`` near 1). Needs an actor head. Default False.
    :param koopman_lr: learning rate of the prediction-loss optimiser of the dynamics (1e-3).
    :param encoder_lr: learning rate of the encoder and W under the critic and auxiliary
        losses (default: the critic's).
    :param encoder_updates: ``"per_loss"`` (default): the auxiliary losses step the encoder and W
        with their own Adam (CURL's encoder and CPC optimisers), the critic loss through the
        critic's; ``"joint"``: one Adam step on the sum of the critic and auxiliary losses. On
        pixels the joint step let the critic's gradient collapse the latent in the first few
        hundred updates (docs/choices.md).
    :param prediction_trains_encoder: with an actor head (``actor_features`` ``"own_head"`` or
        ``"latent_head"``), L_pred's gradient passes through the head into the encoder: the
        representation is shaped to be linearly predictable in the LQR's latent (the paper's "next
        latent prediction loss for regularising the Koopman embedding"; SPR's and KSL's latent
        prediction on the shared encoder). The head's own weights stay the actor loss's. Per loss,
        that gradient steps the encoder through its own Adam (``koopman_optimizer``'s encoder group,
        ``encoder_lr``): in the contrastive loss's Adam it was 1-5% of the contrastive gradient at
        the trunk and moved nothing. False (default): L_pred trains the dynamics only (To-KPM).
        With ``"shared"`` L_pred always trains the encoder, so the option is refused there.
    :param self_predictive: add the SPR-form latent loss (``sb3_robokoop.self_predictive``): the Koopman
        rollout of the actor's latent, started from the encoder with gradient, is matched by a cosine
        error to an EMA encoder and head's latents of the later frames, through a projection and a
        predictor of its own; it steps the encoder with its own Adam. Needs an actor head and
        ``encoder_updates="per_loss"``. Default False.
    :param self_predictive_head: let the SPR-form loss step the actor's head too (its Adam then holds the
        head beside the encoder), so that the latent the LQR acts on is itself shaped to be linearly
        predictable; by default the head is the actor loss's alone. Needs ``self_predictive=True``.
    :param self_predictive_target: what the SPR-form loss predicts: ``"latent"`` (default), the later latents
        themselves (SPR's form); ``"change"``, their change from the start's latent, in which what never moves
        within an episode cancels (``sb3_robokoop.self_predictive``). Only with ``self_predictive=True``.
    :param self_predictive_transition: what rolls the SPR-form loss's latent forward: ``"dynamics"`` (default), the
        policy's dynamics, which L_pred fits and the LQR plans with; ``"mlp"``, SPR's own kind of transition owned
        by the loss and trained by it alone (``sb3_robokoop.transition.MlpTransition``), while L_pred keeps fitting
        the dynamics to the latent. Only with ``self_predictive=True``.
    :param self_predictive_encoder_lr_scale: the SPR-form loss's learning rate for the encoder (and the actor's
        head with ``self_predictive_head``) as a fraction of ``encoder_lr``; its projection and predictor keep
        ``encoder_lr``. Each per-loss Adam takes a step of about its learning rate whatever its loss's scale, so
        this, not a loss coefficient, sets how far that loss moves the encoder beside the critic's and the
        contrastive loss's steps. 0: the loss trains its own heads only. Default 1.0; only with ``self_predictive=True``.
    :param feedforward_control: add a learned feedforward control to the LQR's, ``u = -K_0 z + k_0 + u_ff`` (LQR
        tracking's reference control; ``u_ff`` starts at 0): the free constant in the action that the MLP actor's last
        bias gives and the LQR's mean otherwise lacks. On ball_in_cup-catch it centred the mean but did not widen the
        actor head's latent (docs/diagnostics.md). Needs ``controller="lqr"``. Default False.
    :param exploration_std: ``"constant"`` (default): a learnable log-std per action dimension;
        ``"latent"``: a linear map of the actor's latent (state-dependent, as CURL's and SB3's actors),
        starting at ``log_std_init`` everywhere.
    :param weight_init: ``"default"``: PyTorch's layer initialisation; ``"orthogonal"``: orthogonal Linear
        weights and delta-orthogonal convolutions with zero biases (SAC-AE's, CURL's and DrQ's scheme; see
        ``sb3_robokoop.initialisation``) for the encoder, the actor's head or MLP and the Q networks. The
        dynamics, Q, R, the goal latent, the exploration std and the contrastive W keep their own starts.
    :param augmentation_noise: multiplicative noise scale for state observations (MlpPolicy).
    :param observation_space: the observation space, as in ``SACPolicy``.
    :param action_space: the bounded ``Box`` of actions, as in ``SACPolicy``.
    :param lr_schedule: the learning-rate schedule, as in ``SACPolicy``.
    :param activation_fn: the activation of the Q networks, as in ``SACPolicy``.
    :param use_sde: must be False (gSDE is not supported).
    :param use_expln: as in ``SACPolicy`` (gSDE only).
    :param clip_mean: as in ``SACPolicy`` (gSDE only).
    :param features_extractor_class: the encoder (``KoopmanCnnEncoder`` for pixels, ``KoopmanMlpEncoder`` for
        states).
    :param normalize_images: divide uint8 frames by 255, as in ``SACPolicy``.
    :param optimizer_class: the optimiser of every part, as in ``SACPolicy`` (Adam).
    :param optimizer_kwargs: its keyword arguments, as in ``SACPolicy``.
    :param n_critics: the number of Q networks (2: twin Q).
    :param share_features_extractor: must be True: actor and critic share the encoder, as in CURL.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        use_sde: bool = False,
        log_std_init: float = -1.0,
        use_expln: bool = False,
        clip_mean: float = 2.0,
        features_extractor_class: type[BaseFeaturesExtractor] = KoopmanCnnEncoder,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = True,
        dynamics: str = "spectral",
        mu_init: str = "constant",
        omega_init: str = "increasing",
        dt_init: float | None = None,
        dt_range: float = 2.0,
        control: str = "continuous",
        control_bound: float | None = None,
        lqr_horizon: int = 5,
        q_init: float = 1.0,
        r_init: float = 1.0,
        controller: str = "lqr",
        actor_features: str = "own_head",
        actor_head_arch: list[int] | tuple[int, ...] = (),
        actor_head_centring: bool = False,
        koopman_lr: float = 1e-3,
        encoder_lr: float | None = None,
        encoder_updates: str = "per_loss",
        prediction_trains_encoder: bool = False,
        self_predictive: bool = False,
        self_predictive_head: bool = False,
        self_predictive_target: str = "latent",
        self_predictive_transition: str = "dynamics",
        self_predictive_encoder_lr_scale: float = 1.0,
        exploration_std: str = "constant",
        feedforward_control: bool = False,
        weight_init: str = "default",
        augmentation_noise: float = 0.01,
    ) -> None:
        if use_sde:
            raise ValueError("use_sde=True is not supported by RoboKoop: exploration noise is a learnable diagonal std")
        for name, value, allowed in (("dynamics", dynamics, DYNAMICS), ("controller", controller, CONTROLLERS),
                                     ("actor_features", actor_features, ACTOR_FEATURES),
                                     ("encoder_updates", encoder_updates, ENCODER_UPDATES),
                                     ("exploration_std", exploration_std, EXPLORATION_STDS),
                                     ("self_predictive_target", self_predictive_target, SELF_PREDICTIVE_TARGETS),
                                     ("self_predictive_transition", self_predictive_transition,
                                      SELF_PREDICTIVE_TRANSITIONS),
                                     ("weight_init", weight_init, WEIGHT_INITS)):
            if value not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
        for name, flag in (("prediction_trains_encoder", prediction_trains_encoder), ("self_predictive", self_predictive),
                           ("self_predictive_head", self_predictive_head), ("feedforward_control", feedforward_control),
                           ("actor_head_centring", actor_head_centring)):
            if not isinstance(flag, bool):
                raise ValueError(f"{name} must be True or False, got {flag!r}")
        if not isinstance(actor_head_arch, (list, tuple)):
            raise ValueError(f"actor_head_arch must be a list of positive layer widths (e.g. [1024], or [] for none), "
                             f"got {actor_head_arch!r}")
        actor_head_arch = [check_int(f"actor_head_arch[{i}]", width) for i, width in enumerate(actor_head_arch)]
        if actor_head_arch and actor_features == "shared":
            raise ValueError("actor_head_arch needs an actor head (actor_features 'own_head' or 'latent_head'); with "
                             f"actor_features='shared' there is no head to give hidden layers, got {actor_head_arch}")
        if actor_head_centring and actor_features == "shared":
            raise ValueError("actor_head_centring=True needs an actor head (actor_features 'own_head' or 'latent_head'); "
                             "with actor_features='shared' there is no head to centre")
        if feedforward_control and controller != "lqr":
            raise ValueError(f"feedforward_control=True needs controller='lqr' (the MLP mean has biases of its own), "
                             f"got controller={controller!r}")
        if dynamics == "mlp" and controller != "mlp":
            raise ValueError(f"dynamics='mlp' needs controller='mlp': the LQR needs linear dynamics (spectral or dense), "
                             f"got controller={controller!r}")
        _check_self_predictive_options(self_predictive, self_predictive_head, self_predictive_target,
                                       self_predictive_transition, self_predictive_encoder_lr_scale, actor_features, encoder_updates)
        if prediction_trains_encoder and actor_features == "shared":
            raise ValueError("prediction_trains_encoder=True needs an actor head (actor_features 'own_head' or 'latent_head'); "
                             "with actor_features='shared' the prediction loss always trains the encoder")
        if not share_features_extractor:
            raise ValueError("RoboKoop shares one encoder between actor and critic (share_features_extractor must be True)")
        if isinstance(observation_space, spaces.Box) and features_extractor_class is KoopmanCnnEncoder:
            if observation_space.dtype != np.uint8 or len(observation_space.shape) != 3:
                raise ValueError(f"CnnPolicy needs uint8 image observations (H, W, 3 x frames, values 0-255), got "
                                 f"{observation_space}; scale float images to uint8, or use MlpPolicy for flat vectors")
        self.koopman_options = dict(dynamics=dynamics, mu_init=mu_init, omega_init=omega_init, dt_init=dt_init, dt_range=dt_range,
                                    control=control, control_bound=control_bound, lqr_horizon=lqr_horizon, q_init=q_init,
                                    r_init=r_init, controller=controller,
                                    actor_features=actor_features, actor_head_arch=actor_head_arch,
                                    actor_head_centring=actor_head_centring,
                                    koopman_lr=koopman_lr, encoder_lr=encoder_lr,
                                    encoder_updates=encoder_updates, prediction_trains_encoder=prediction_trains_encoder,
                                    self_predictive=self_predictive, self_predictive_head=self_predictive_head,
                                    self_predictive_target=self_predictive_target,
                                    self_predictive_transition=self_predictive_transition,
                                    self_predictive_encoder_lr_scale=self_predictive_encoder_lr_scale,
                                    exploration_std=exploration_std, feedforward_control=feedforward_control,
                                    weight_init=weight_init,
                                    augmentation_noise=augmentation_noise)
        super().__init__(observation_space, action_space, lr_schedule, net_arch=net_arch or [1024, 1024],
                         activation_fn=activation_fn, log_std_init=log_std_init, features_extractor_class=features_extractor_class,
                         features_extractor_kwargs=features_extractor_kwargs, normalize_images=normalize_images,
                         optimizer_class=optimizer_class, optimizer_kwargs=optimizer_kwargs, n_critics=n_critics,
                         share_features_extractor=True)

    def _make_dynamics(self, n_modes: int, action_dim: int) -> nn.Module:
        opts = self.koopman_options
        if opts["dynamics"] == "dense":
            return DenseKoopman(n_modes, action_dim)
        if opts["dynamics"] == "mlp":
            return MlpTransition(n_modes, action_dim)
        return SpectralKoopman(n_modes, action_dim, mu_init=opts["mu_init"], omega_init=opts["omega_init"],
                               dt_init=opts["dt_init"], dt_range=opts["dt_range"], control=opts["control"],
                               control_bound=opts["control_bound"])

    def _build(self, lr_schedule: Schedule) -> None:
        opts = self.koopman_options
        action_dim = int(np.prod(self.action_space.shape))
        orthogonal = opts["weight_init"] == "orthogonal"
        self.encoder = self.make_features_extractor()
        if orthogonal:
            orthogonal_init_(self.encoder)
        self.key_encoder = self.make_features_extractor()
        self.key_encoder.load_state_dict(self.encoder.state_dict())
        self.key_encoder.requires_grad_(False)
        features_dim = self.encoder.features_dim
        dynamics = self._make_dynamics(features_dim // 2, action_dim)
        lqr = LQRCost(features_dim, action_dim, q_init=opts["q_init"], r_init=opts["r_init"], horizon=opts["lqr_horizon"])
        self.actor = LQRActor(self.observation_space, self.action_space, self.encoder, self.key_encoder, dynamics, lqr,
                              log_std_init=self.actor_kwargs["log_std_init"], controller=opts["controller"],
                              hidden_dim=max(self.critic_kwargs["net_arch"] or [1024]),
                              normalize_images=self.normalize_images,
                              koopman_head=self._make_actor_head(opts["actor_features"]),
                              head_input="latent" if opts["actor_features"] == "latent_head" else "trunk",
                              exploration_std=opts["exploration_std"], feedforward_control=opts["feedforward_control"],
                              ).to(self.device)
        critic_kwargs = dict(self.critic_kwargs, features_dim=features_dim, share_features_extractor=True)
        self.critic = RoboKoopCritic(features_extractor=self.encoder, **critic_kwargs).to(self.device)
        if orthogonal:
            for module in (self.actor.koopman_head, self.actor.mlp_head, *self.critic.q_networks):
                if module is not None:
                    orthogonal_init_(module)
        self.critic_target = RoboKoopCritic(features_extractor=self.key_encoder, **critic_kwargs).to(self.device)
        for target_net, net in zip(self.critic_target.q_networks, self.critic.q_networks):
            target_net.load_state_dict(net.state_dict())
        self.critic_target.set_training_mode(False)
        self.critic_target.requires_grad_(False)
        self.contrastive = ContrastiveHead(features_dim).to(self.device)

        lr = lr_schedule(1)
        optimizer_kwargs = dict(self.optimizer_kwargs)
        if fused_adam_available(self.optimizer_class, self.device):  # one kernel per step instead of one per tensor list
            optimizer_kwargs.setdefault("fused", True)
        shared = ("features_extractor.", "goal_encoder.")
        actor_params = [p for name, p in self.actor.named_parameters() if not name.startswith(shared)]
        self.actor.optimizer = self.optimizer_class(actor_params, lr=lr, **optimizer_kwargs)
        encoder_lr = opts["encoder_lr"] if opts["encoder_lr"] is not None else lr
        encoder_params, contrastive_params = list(self.encoder.parameters()), list(self.contrastive.parameters())
        per_loss = opts["encoder_updates"] == "per_loss"
        self.critic.optimizer = self.optimizer_class(
            [{"params": self.critic.q_parameters()},
             {"params": encoder_params if per_loss else encoder_params + contrastive_params, "lr": encoder_lr}],
            lr=lr, **optimizer_kwargs)
        self.auxiliary_optimizer = (self.optimizer_class(encoder_params + contrastive_params, lr=encoder_lr, **optimizer_kwargs)
                                    if per_loss else None)
        # L_pred's own Adam: the dynamics, and per loss with prediction_trains_encoder the encoder too
        prediction_groups = [{"params": list(self.actor.dynamics.parameters())}]
        if per_loss and opts["prediction_trains_encoder"]:
            prediction_groups.append({"params": encoder_params, "lr": encoder_lr})
        self.koopman_optimizer = self.optimizer_class(prediction_groups, lr=opts["koopman_lr"], **optimizer_kwargs)
        self.self_predictive, self.self_predictive_optimizer = None, None
        if opts["self_predictive"]:
            own_transition = (MlpTransition(features_dim // 2, action_dim)
                              if opts["self_predictive_transition"] == "mlp" else None)
            self.self_predictive = SelfPredictiveHead(self.actor.koopman_head, features_dim,
                                                      target=opts["self_predictive_target"],
                                                      transition=own_transition).to(self.device)
            head_params = list(self.actor.koopman_head.parameters()) if opts["self_predictive_head"] else []
            scale = opts["self_predictive_encoder_lr_scale"]
            # one group at the full step, as every zip saved before the scale existed holds
            groups = ([{"params": encoder_params + head_params + self.self_predictive.trainable_parameters()}] if scale == 1.0
                      else [{"params": encoder_params + head_params, "lr": encoder_lr * scale},
                            {"params": self.self_predictive.trainable_parameters()}])
            self.self_predictive_optimizer = self.optimizer_class(groups, lr=encoder_lr, **optimizer_kwargs)

    def _make_actor_head(self, actor_features: str) -> nn.Module | None:
        """The actor's own head (``actor_head_centring``'s centring, ``actor_head_arch``'s hidden layers,
        Linear + LayerNorm): on the trunk (``own_head``), on the latent (``latent_head``), or none."""
        hidden_dims = tuple(self.koopman_options["actor_head_arch"])
        centre = self.koopman_options["actor_head_centring"]
        if actor_features == "own_head":
            return self.encoder.make_head(hidden_dims, centre)
        if actor_features == "latent_head":
            return latent_head(self.encoder.features_dim, self.encoder.features_dim, hidden_dims, centre)
        return None

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(self.koopman_options)
        return data

    @property
    def prediction_trains_encoder(self) -> bool:
        return self.koopman_options["prediction_trains_encoder"]

    @property
    def is_image_policy(self) -> bool:
        return isinstance(self.encoder, KoopmanCnnEncoder)

    def augment(self, observations: th.Tensor, dtype: th.dtype = th.float32) -> th.Tensor:
        """Training view of raw observations: a random crop of uint8 frames scaled to [0, 1], or noisy states.

        ``dtype`` lets the bf16 profile convert the crops straight to bfloat16 (half the memory traffic).

        :param observations: raw observations (uint8 frames or states).
        :param dtype: the floating dtype of the result.
        """
        if self.is_image_policy:
            crops = random_crop(observations, self.encoder.crop_size)
            if self.encoder.channels_last:
                crops = crops.contiguous(memory_format=th.channels_last)
            return crops.to(dtype).mul_(1.0 / 255.0)
        return multiplicative_noise(observations.float(), self.koopman_options["augmentation_noise"])

    def goal_observation_from_frame(self, frame: np.ndarray) -> np.ndarray | None:
        """Lay a goal frame ``(H, W, 3)`` out like an observation (stacked, channel-first), or None if it cannot be.

        :param frame: the goal frame (H, W, 3) uint8.
        """
        shape = self.observation_space.shape
        if not self.is_image_policy or frame is None or frame.ndim != 3 or frame.shape[2] != 3:
            return None
        channels_first = np.transpose(frame, (2, 0, 1))
        stacked = np.concatenate([channels_first] * (shape[0] // 3), axis=0)
        return stacked if stacked.shape == shape else None


class CnnPolicy(RoboKoopPolicy):
    """RoboKoop policy for stacked pixel observations (CURL conv encoder)."""


class MlpPolicy(RoboKoopPolicy):
    """RoboKoop policy for state vectors (MLP encoder, multiplicative-noise augmentation).

    Sized for a state vector rather than a frame: Q networks [256, 256] (SB3 SAC's MlpPolicy
    default) and 32 complex modes (``features_dim=64``) unless given: the pixel sizes (1024-wide
    critic, 256 reals) cost a state run far more time for no gain (docs/choices.md).

    :param features_extractor_class: the state encoder (``KoopmanMlpEncoder``).
    :param net_arch: the Q networks' hidden layers, as in ``RoboKoopPolicy``.
    :param features_extractor_kwargs: the encoder's keyword arguments.
    """

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = KoopmanMlpEncoder,
                 net_arch: list[int] | dict[str, list[int]] | None = None, features_extractor_kwargs: dict[str, Any] | None = None,
                 **kwargs: Any):
        super().__init__(*args, features_extractor_class=features_extractor_class, net_arch=net_arch or [256, 256],
                         features_extractor_kwargs={"features_dim": 64, **(features_extractor_kwargs or {})}, **kwargs)
