"""RoboKoop: soft actor-critic with a contrastive spectral Koopman encoder and an LQR actor.

One gradient step (``_gradient_step``), with every image encoded exactly once (h: the
encoder's trunk features, the convolutions; z: its head's latent; y: the actor's own head
on the detached trunk, the Koopman latent of the LQR, ``actor_features="own_head"``)::

    o_t --crop--> encoder (grad) ---------> h_t -> z_t ------> critic loss, L_cst anchor
                                             h_t.detach -> y_t  actor, L_pred start
    o_t --crop'-> key encoder (no grad) ---> z+                (L_cst positive)
    o_{t+n}, o_{t+1..t+H} --crop--> key encoder --> z_{t+n}, y_{t+1..t+H}  (critic target, L_pred targets)

    critic:  Q_i(z_t, u_t) vs G_t + gamma^n (1 - d) (min_i Q_targ,i(z_{t+n}, u') - alpha log pi(u'|y_{t+n}))
             (G_t = sum_{k<n} gamma^k r_{t+k}; n = ``n_step``, 1 by default: SAC's r_t + gamma (1 - d) ...)
    per loss (``encoder_updates="per_loss"``), every gradient taken before any step, each by its own Adam:
             critic loss                -> Q nets, encoder              (critic.optimizer)
             c_cst L_cst                -> encoder, W                   (auxiliary_optimizer)
             c_pred L_pred (y_t detached) -> Koopman dynamics          (koopman_optimizer)
             (``"joint"``: one backward of the sum and one Adam step over Q nets, encoder and W)
    actor:   u ~ tanh(N(-K y_t + k, sigma));  loss = alpha log pi - min_i Q_i(z_t detached, u)
             -> own head, Koopman dynamics, Q, R, goal latent, sigma (the encoder gets no actor gradient)
    alpha:   loss = -log alpha (log pi + target entropy)
    targets: Q_targ <- tau-EMA of Q (critic tau 0.01); key encoder <- EMA of encoder (encoder tau 0.05)

With ``self_predictive`` (policy option) the SPR-form loss L_spr adds one more Adam step: y_t through the
head with gradient into the encoder, rolled out by the Koopman dynamics, projected and matched by a cosine to
an EMA head's latents of o_{t+1..t+H} (``sb3_robokoop.self_predictive``); its targets follow by the encoder tau.

With ``actor_features="shared"`` y is z itself (detached for the actor), and L_pred trains
the encoder too. The next action u' is taken from the key encoder's features of o_{t+1}
(CURL encodes o_{t+1} a second time with the online encoder for it); the actor step uses
the features of o_t from before the critic's update (CURL re-encodes). Both save an
encoder pass (docs/choices.md lists them).
"""

from __future__ import annotations

import warnings
from typing import Any, ClassVar, NamedTuple

import gymnasium as gym
import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.sac import SAC

from sb3_robokoop.buffers import SequenceReplayBuffer
from sb3_robokoop.callbacks import AuxiliaryLossCallback
from sb3_robokoop.exploration import ColoredExplorationNoise, episode_steps_of
from sb3_robokoop.precision import check_bf16_setting, resolve_bf16
from sb3_robokoop.returns import NStepReturns, n_step_returns
from sb3_robokoop.robokoop.policies import CnnPolicy, MlpPolicy, RoboKoopPolicy
from sb3_robokoop.step_budget import part
from sb3_robokoop.validation import check_int, check_non_negative

#: ``goal_source`` of a goal given by ``RoboKoop.set_goal``.
GOAL_FRAME = "goal frame (set_goal)"


def soft_update(params, target_params, tau: float) -> None:
    """``target <- (1 - tau) target + tau param`` in place, for each pair (SB3's ``polyak_update``).

    One ``lerp_`` pass per tensor instead of SB3's ``mul_`` then ``add``: the targets (the twin Q
    networks and the key encoder, 8M numbers at the CPU profile) are read and written once per
    step instead of twice (``benchmark_compute.py --step-parts``). The same update up to
    rounding (tested against SB3's).

    :param params: the online parameters.
    :param target_params: the target parameters, updated in place.
    :param tau: the EMA rate.
    """
    with th.no_grad():
        for param, target in zip(params, target_params, strict=True):
            target.lerp_(param, tau)


def constant_share(outputs: th.Tensor) -> float:
    """How much of a batch of outputs (B, d) is one vector shared by every sample: the RMS of their batch mean over
    their RMS, from 0 (nothing shared) to 1 (every sample gives the same vector). Before a LayerNorm, a share near 1
    means every input is mapped to nearly the same latent, whatever their differences, since the LayerNorm rescales
    by the whole vector's size.

    :param outputs: the outputs (B, d).
    """
    return (outputs.mean(dim=0).pow(2).mean() / outputs.pow(2).mean()).sqrt().item()


class Encodings(NamedTuple):
    """The encodings of one gradient step's batch (B samples, the first P also predicted H steps).

    ``latents`` z_t (B, 2n, with grad: the critic's input), ``positives`` z+ and ``next_latents``
    z_{t+n'} (B, 2n, key encoder; o_{t+1} with the one-step target); in the Koopman latent the LQR acts on (the encoder's, or the
    actor's own head's): ``next_koopman`` (B, 2n) for the next action, ``targets``
    z_{t+1..t+H} (P, H, 2n) and ``prediction_inputs`` z_t (P, 2n) of the prediction loss;
    ``actor_latents``: y_t (B, 2n) for the actor loss, the own head's on the detached trunk, with
    grad to the head (None without one: the actor then takes ``latents`` detached). With the SPR-form loss
    (``self_predictive``): ``self_predictive_inputs`` y_t (P, 2n) through the head with grad into the
    encoder, ``self_predictive_targets`` (P, H, 2n), the EMA head's latents of o_{t+1..t+H}, and with its
    ``"change"`` target ``self_predictive_start_target`` (P, 2n), the EMA head's latent of o_t. With DrQ's
    averaging, ``next_latents`` and ``next_koopman`` hold K crops of o_{t+n'} (K B rows, crop-major) and
    ``critic_latents`` M crops of o_t (M B rows with grad, ``latents`` its first B). The head is
    run once per step, inside the encodings' one bf16 autocast region (each region casts its
    weights, 5M at 64 px, anew); the critic step leaves it unchanged, so it is still current
    when the actor step uses it, except where the SPR-form loss steps the head too
    (``self_predictive_head``): the actor step then runs the head again on ``actor_head_inputs``.
    """

    latents: th.Tensor
    positives: th.Tensor
    next_latents: th.Tensor
    targets: th.Tensor
    actor_latents: th.Tensor | None
    next_koopman: th.Tensor
    prediction_inputs: th.Tensor
    self_predictive_inputs: th.Tensor | None = None
    self_predictive_targets: th.Tensor | None = None
    critic_latents: th.Tensor | None = None
    actor_head_inputs: th.Tensor | None = None
    self_predictive_start_target: th.Tensor | None = None


def _iter_callbacks(callback: BaseCallback):
    yield callback
    if isinstance(callback, CallbackList):
        for child in callback.callbacks:
            yield from _iter_callbacks(child)


class RoboKoop(SAC):
    """RoboKoop: SAC whose features extractor is the contrastive spectral Koopman encoder and whose actor's mean is a
    finite-horizon LQR control of the learned latent dynamics. The defaults are the paper's hyperparameter table; the
    CPU profile (``hyperparams/robokoop_cpu.yml``) changes the crop, batch, latent size, strides and targets
    (docs/choices.md says why). Arguments marked "as in SAC" mean what they mean for
    :class:`stable_baselines3.SAC`.

    :param policy: ``"CnnPolicy"`` (stacked pixels), ``"MlpPolicy"`` (state vectors) or a ``RoboKoopPolicy``
        subclass. Policy options (dynamics, eigenvalue initialisation, LQR horizon, Q/R init, encoder size, crop)
        go in ``policy_kwargs``.
    :param env: the environment or its Gymnasium id, as in SAC; one env (``n_envs=1``), a ``Box`` action space.
    :param learning_rate: actor and critic learning rate (1e-3), or a schedule, as in SAC.
    :param buffer_size: replay capacity in transitions (100 000).
    :param learning_starts: uniformly random steps before the first gradient step (1000).
    :param batch_size: samples per gradient step (128).
    :param tau: EMA rate of the critic's target networks (0.01).
    :param gamma: discount (0.99).
    :param train_freq: environment steps between updates, as in SAC (1).
    :param gradient_steps: gradient steps per update, as in SAC (1).
    :param replay_buffer_class: the replay buffer; the default ``SequenceReplayBuffer`` also samples the H-step
        sequences the latent prediction and n-step targets need, and another class must too.
    :param replay_buffer_kwargs: keyword arguments of the replay buffer, as in SAC.
    :param ent_coef: the entropy temperature, as in SAC: ``"auto_0.1"`` learns it from 0.1.
    :param target_update_interval: gradient steps between target-network updates, as in SAC (1).
    :param target_entropy: the entropy target of the learned temperature, as in SAC (``"auto"``: -dim(A)).
    :param use_sde: must be False: SAC's gSDE is not supported (refused here and in ``policy_kwargs``).
    :param encoder_tau: EMA rate of the key encoder (0.05).
    :param koopman_horizon: H, the number of latent steps the prediction loss L_pred rolls out (5).
    :param n_step: n of the critic's n-step TD target (1: SAC's one-step target; at most H, since the buffer's
        H-step sequences carry the rewards; ``sb3_robokoop.returns``).
    :param koopman_coef: weight of L_pred, the paper's Koopman fit coefficient (0.1).
    :param contrastive_coef: weight of the contrastive loss L_cst (1.0).
    :param auxiliary_losses: install the default ``AuxiliaryLossCallback`` in ``learn`` when none is given
        (False: the SAC losses only).
    :param alpha_lr: learning rate of the temperature (1e-4).
    :param alpha_beta: Adam's beta1 for the temperature (0.5).
    :param actor_update_freq: gradient steps per actor and temperature update (1).
    :param prediction_batch_fraction: share of the batch that gets the H-step prediction loss (0.25; 1.0: every
        sample). Its targets o_{t+2..t+H} are the only frames a step encodes beyond a CURL step's.
    :param bf16: bfloat16 autocast of the encoders and critics: ``False`` (default), ``True``, or ``"auto"``: only
        where the processor runs bf16 natively (AVX512_BF16 or AMX on x86, a GPU with bf16), else fp32
        (``sb3_robokoop.precision``). ``use_bf16`` holds the resolved choice and ``bf16_reason`` why.
    :param fp32_q_heads: keep the Q networks in fp32 when bf16 is on (bf16's 8 significant bits round a Q value
        near 100 to steps of 0.5).
    :param target_augmentations: K, DrQ's target averaging: the critic target is the mean of the soft target values
        of K independent augmentations of o_{t+n} (1: CURL's single one).
    :param critic_augmentations: M, DrQ's critic averaging: the critic loss is the mean over M independent
        augmentations of o_t against the same target (1: one). The other losses use the first.
    :param exploration_noise_color: beta, the exponent of the rollout noise's power spectrum ``1 / f^beta``: 0
        (default) SAC's white noise, drawn afresh at every step; 1 pink noise, correlated in time over an episode
        (``sb3_robokoop.exploration``). Only the order of the noise in time changes: each action is still drawn from
        the policy's distribution, and the losses are SAC's.
    :param exploration_noise_steps: the colored noise's sequence length in agent steps (None: the episode's length,
        from the env's ``TimeLimit`` or its ``episode_steps``). Only with ``exploration_noise_color > 0``.
    :param diagnostics_interval: gradient steps between diagnostics (each loss's gradient norm at the encoder, the
        latent spreads, the LQR gain, the closed-loop spectral radius), logged to TensorBoard.
    :param stats_window_size: episodes the rollout statistics average over, as in SAC (100).
    :param tensorboard_log: folder of the TensorBoard logs, as in SAC.
    :param policy_kwargs: keyword arguments of the policy (``RoboKoopPolicy``).
    :param verbose: 0 silent, 1 training information, 2 debug, as in SAC.
    :param seed: the seed of the random generators, as in SAC.
    :param device: ``"cpu"``, ``"cuda"`` or ``"auto"``, as in SAC.
    :param _init_setup_model: build the networks at construction, as in SAC (``load`` passes False).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"CnnPolicy": CnnPolicy, "MlpPolicy": MlpPolicy}
    policy: RoboKoopPolicy

    def __init__(
        self,
        policy: str | type[RoboKoopPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 100_000,
        learning_starts: int = 1000,
        batch_size: int = 128,
        tau: float = 0.01,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        replay_buffer_class: type[ReplayBuffer] | None = SequenceReplayBuffer,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        ent_coef: str | float = "auto_0.1",
        target_update_interval: int = 1,
        target_entropy: str | float = "auto",
        use_sde: bool = False,
        encoder_tau: float = 0.05,
        koopman_horizon: int = 5,
        n_step: int = 1,
        koopman_coef: float = 0.1,
        contrastive_coef: float = 1.0,
        auxiliary_losses: bool = True,
        alpha_lr: float = 1e-4,
        alpha_beta: float = 0.5,
        actor_update_freq: int = 1,
        prediction_batch_fraction: float = 0.25,
        bf16: bool | str = False,
        fp32_q_heads: bool = False,
        target_augmentations: int = 1,
        critic_augmentations: int = 1,
        exploration_noise_color: float = 0.0,
        exploration_noise_steps: int | None = None,
        diagnostics_interval: int = 100,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        for name, value in (("koopman_horizon", koopman_horizon), ("actor_update_freq", actor_update_freq),
                            ("batch_size", batch_size), ("n_step", n_step),
                            ("target_augmentations", target_augmentations), ("critic_augmentations", critic_augmentations),
                            ("diagnostics_interval", diagnostics_interval)):
            check_int(name, value)
        self.target_augmentations, self.critic_augmentations = target_augmentations, critic_augmentations
        if n_step > koopman_horizon:
            raise ValueError(f"n_step must be in [1, koopman_horizon={koopman_horizon}] (the sampled sequences' length), "
                             f"got {n_step}")
        self.n_step = n_step
        for name, value in (("encoder_tau", encoder_tau), ("tau", tau)):
            if not 0.0 < value <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {value!r}")
        koopman_coef = check_non_negative("koopman_coef", koopman_coef)
        contrastive_coef = check_non_negative("contrastive_coef", contrastive_coef)
        self.encoder_tau, self.koopman_horizon, self.koopman_coef = encoder_tau, koopman_horizon, koopman_coef
        self.contrastive_coef, self.auxiliary_losses = contrastive_coef, auxiliary_losses
        self.alpha_lr, self.alpha_beta, self.actor_update_freq = alpha_lr, alpha_beta, actor_update_freq
        if not 0.0 < prediction_batch_fraction <= 1.0:
            raise ValueError(f"prediction_batch_fraction must be in (0, 1], got {prediction_batch_fraction!r}")
        self.bf16, self.diagnostics_interval = check_bf16_setting(bf16), diagnostics_interval
        self.prediction_batch_fraction = prediction_batch_fraction
        if not isinstance(fp32_q_heads, bool):
            raise ValueError(f"fp32_q_heads must be True or False, got {fp32_q_heads!r}")
        self.fp32_q_heads = fp32_q_heads
        self.exploration_noise_color = check_non_negative("exploration_noise_color", exploration_noise_color)
        if exploration_noise_steps is not None:
            check_int("exploration_noise_steps", exploration_noise_steps)
        self.exploration_noise_steps = exploration_noise_steps
        self._exploration_noise: ColoredExplorationNoise | None = None
        if use_sde or (policy_kwargs or {}).get("use_sde"):
            raise ValueError("use_sde must be False: RoboKoop explores with a learnable diagonal std around the LQR "
                             "control (gSDE is not supported)")
        if isinstance(env, str):
            env = gym.make(env)
        if env is not None:
            self._check_observation_space(env.observation_space)
            self._check_action_space(env.action_space)
            n_envs = getattr(env, "num_envs", 1)
            if n_envs != 1:
                raise ValueError(f"RoboKoop trains on one environment (n_envs=1): its replay keeps one stream of sequences; "
                                 f"got n_envs={n_envs}")
        self.goal_source = "learned latent"
        self.aux_callback: AuxiliaryLossCallback | None = None
        super().__init__(
            policy, env, learning_rate=learning_rate, buffer_size=buffer_size, learning_starts=learning_starts,
            batch_size=batch_size, tau=tau, gamma=gamma, train_freq=train_freq, gradient_steps=gradient_steps,
            replay_buffer_class=replay_buffer_class, replay_buffer_kwargs=replay_buffer_kwargs, ent_coef=ent_coef,
            target_update_interval=target_update_interval, target_entropy=target_entropy,
            stats_window_size=stats_window_size, tensorboard_log=tensorboard_log, policy_kwargs=policy_kwargs,
            verbose=verbose, seed=seed, device=device, _init_setup_model=False,
        )
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ set-up
    @staticmethod
    def _check_observation_space(observation_space: spaces.Space) -> None:
        if not isinstance(observation_space, spaces.Box):
            raise ValueError(f"RoboKoop needs a Box observation space: uint8 images (H, W, 3 x frames) for CnnPolicy or "
                             f"flat vectors for MlpPolicy; got {observation_space} (flatten a Dict, e.g. with "
                             "gymnasium.wrappers.FlattenObservation)")

    @staticmethod
    def _check_action_space(action_space: spaces.Space) -> None:
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"RoboKoop needs a continuous Box action space, got {action_space}")
        if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
            raise ValueError(f"RoboKoop needs a bounded action space (finite low and high), got {action_space}")

    def _setup_model(self) -> None:
        if not (isinstance(self.policy_class, type) and issubclass(self.policy_class, RoboKoopPolicy)):
            raise ValueError(
                f"RoboKoop needs a RoboKoopPolicy, got {self.policy_class!r}; a model saved by another algorithm must be "
                "loaded with that algorithm's class"
            )
        self._check_action_space(self.action_space)
        if self.replay_buffer_class is None:
            self.replay_buffer_class = SequenceReplayBuffer
        if issubclass(self.replay_buffer_class, SequenceReplayBuffer):
            kwargs = dict(self.replay_buffer_kwargs or {})
            is_image = isinstance(self.observation_space, spaces.Box) and len(self.observation_space.shape) == 3
            encoder_kwargs = (self.policy_kwargs or {}).get("features_extractor_kwargs") or {}
            kwargs.setdefault("frame_stack", encoder_kwargs.get("frame_stack", 3) if is_image else 1)
            self.replay_buffer_kwargs = kwargs
        super()._setup_model()
        self.use_bf16, self.bf16_reason = resolve_bf16(self.bf16, self.device)  # again on load: the machine may differ
        if self.verbose:
            print(f"RoboKoop: {'bf16 autocast' if self.use_bf16 else 'fp32'} ({self.bf16_reason})")
        if self.ent_coef_optimizer is not None:
            self.ent_coef_optimizer = th.optim.Adam([self.log_ent_coef], lr=self.alpha_lr, betas=(self.alpha_beta, 0.999))
        if self.env is not None and self.goal_source != GOAL_FRAME:  # a set_goal frame survives save/load
            self._set_goal_from_env()

    def set_goal(self, frame: np.ndarray | None) -> None:
        """Make ``frame`` the LQR's target from now on, with no gradient step (``predict`` re-solves the Riccati recursion).

        :param frame: a ``uint8`` frame ``(H, W, 3)`` laid out like the env's frames (what ``goal_image()``
            returns), encoded by the key encoder like the env's goal image; ``None`` returns to the env's goal
            image, or to the learned latent where the env has none. ``goal_source`` says which is in use,
            and the frame is saved with the model.
        """
        actor = self.policy.actor
        if frame is None:
            actor.clear_goal_observation()
            self.goal_source = "learned latent"
            if self.env is not None:
                self._set_goal_from_env()
            return
        if not self.policy.is_image_policy:
            raise ValueError("set_goal needs an image policy (CnnPolicy); a state policy learns its goal latent")
        frame = np.asarray(frame)
        height, width = self.policy.observation_space.shape[1:]
        if frame.dtype != np.uint8 or frame.shape != (height, width, 3):
            raise ValueError(f"set_goal: frame must be a uint8 array of shape ({height}, {width}, 3), laid out like the env's "
                             f"frames; got {frame.dtype} {frame.shape}")
        actor.set_goal_observation(self.policy.goal_observation_from_frame(frame))
        self.goal_source = GOAL_FRAME

    def _set_goal_from_env(self) -> None:
        """Encode the env's goal image as the LQR target when it offers one (``goal_image()``)."""
        try:
            frame = self.env.env_method("goal_image", indices=0)[0]
        except AttributeError:
            frame = None
        observation = self.policy.goal_observation_from_frame(frame) if frame is not None else None
        if observation is not None:
            self.policy.actor.set_goal_observation(observation)
            self.goal_source = "goal image"
        elif not bool(self.policy.actor.has_goal_observation):
            self.goal_source = "learned latent"
        if self.verbose:
            print(f"RoboKoop: LQR goal from the {self.goal_source}")

    def set_parameters(self, load_path_or_dict, exact_match: bool = True, device: th.device | str = "auto") -> None:
        """SB3's ``set_parameters`` (which ``load`` calls), for zips saved under older defaults too: one saved
        before the actor had its own head has no head weights (and no ``actor_features`` in its policy kwargs), one
        saved before the auxiliary losses had their own Adam has no ``auxiliary_optimizer`` state (and no
        ``encoder_updates``). The policy is rebuilt first with the defaults they were trained with
        (``actor_features="shared"``, ``encoder_updates="joint"``), so such a zip loads, and trains on, as saved.

        :param load_path_or_dict: the zip or parameter dict, as in SB3.
        :param exact_match: require every parameter, as in SB3.
        :param device: where the parameters go, as in SB3.
        """
        params = load_path_or_dict
        if not isinstance(params, dict):
            _, params, _ = load_from_zip_file(load_path_or_dict, device=device, load_data=False)
        policy_kwargs = self.policy_kwargs or {}
        legacy = {}
        if (self.policy.actor.koopman_head is not None and "actor_features" not in policy_kwargs
                and not any(".koopman_head." in key for key in params.get("policy", {}))):
            legacy["actor_features"] = "shared"
        if (self.policy.auxiliary_optimizer is not None and "encoder_updates" not in policy_kwargs
                and "policy.auxiliary_optimizer" not in params):
            legacy["encoder_updates"] = "joint"
        if legacy:
            self.policy_kwargs = {**policy_kwargs, **legacy}
            self._setup_model()
        super().set_parameters(params, exact_match=exact_match, device=device)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "aux_callback", "use_bf16", "bf16_reason", "_exploration_noise"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()
        extra = ["policy.koopman_optimizer"] + [f"policy.{name}" for name in ("auxiliary_optimizer", "self_predictive_optimizer")
                                                if getattr(self.policy, name) is not None]
        return [*state_dicts, *extra], tensors

    def learn(self, total_timesteps: int, callback: MaybeCallback = None, log_interval: int = 4, tb_log_name: str = "RoboKoop",
              reset_num_timesteps: bool = True, progress_bar: bool = False):
        """SAC's ``learn``, with the auxiliary-loss callback installed (see ``_init_callback``) and RoboKoop's TensorBoard name.

        :param total_timesteps: agent steps to train for, as in SAC.
        :param callback: callbacks, as in SAC; an ``AuxiliaryLossCallback`` among them replaces the default one.
        :param log_interval: episodes between logs, as in SAC.
        :param tb_log_name: the TensorBoard run's name.
        :param reset_num_timesteps: restart the step count, as in SAC (False continues a run).
        :param progress_bar: show a progress bar, as in SAC.
        """
        return super().learn(total_timesteps, callback=callback, log_interval=log_interval, tb_log_name=tb_log_name,
                             reset_num_timesteps=reset_num_timesteps, progress_bar=progress_bar)

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        """Install the default ``AuxiliaryLossCallback`` unless the caller passed one."""
        callback = super()._init_callback(callback, progress_bar)
        found = [cb for cb in _iter_callbacks(callback) if isinstance(cb, AuxiliaryLossCallback)]
        if len(found) > 1:
            raise ValueError("pass at most one AuxiliaryLossCallback to learn()")
        if found:
            self.aux_callback = found[0]
        elif self.auxiliary_losses:
            self.aux_callback = AuxiliaryLossCallback(self.contrastive_coef, self.koopman_coef)
            self.aux_callback.init_callback(self)
            callback = CallbackList([callback, self.aux_callback])
            callback.init_callback(self)
        else:
            self.aux_callback = None
        return callback

    # ------------------------------------------------------------------ exploration
    def _setup_learn(self, total_timesteps: int, callback: MaybeCallback = None, reset_num_timesteps: bool = True,
                     tb_log_name: str = "run", progress_bar: bool = False):
        """SAC's set-up, and the colored exploration noise when ``exploration_noise_color > 0`` (kept when a
        resumed run's training state brought its own)."""
        new_episode = reset_num_timesteps or self._last_obs is None  # SB3 resets the env then
        result = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if self._exploration_noise is not None and new_episode:
            self._exploration_noise.reset()
        if self.exploration_noise_color > 0 and self._exploration_noise is None:
            steps = self.exploration_noise_steps or episode_steps_of(self.env)
            if steps is None:
                raise ValueError("exploration_noise_steps: the env's episode length is unknown (no TimeLimit and no "
                                 "episode_steps attribute); pass the colored noise's sequence length in agent steps")
            self._exploration_noise = ColoredExplorationNoise(self.exploration_noise_color, int(np.prod(self.action_space.shape)),
                                                              steps, seed=int(np.random.randint(2**31)))
        return result

    def _sample_action(self, learning_starts: int, action_noise=None, n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """SAC's exploration action (random before ``learning_starts``, then a sample of the policy), with the
        policy's standard-normal noise taken from the colored process when ``exploration_noise_color > 0``:
        ``tanh(mu(o_t) + sigma(o_t) * eps_t)``. Returns the action for the env and the scaled one for the buffer."""
        if self._exploration_noise is None or self.num_timesteps < learning_starts:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        observation, _ = self.policy.obs_to_tensor(self._last_obs)
        noise = th.as_tensor(self._exploration_noise.sample(), device=self.device).unsqueeze(0)
        with th.no_grad():
            buffer_action = self.actor.action_from_noise(observation, noise).cpu().numpy()
        if action_noise is not None:
            buffer_action = np.clip(buffer_action + action_noise(), -1, 1)
        return self.policy.unscale_action(buffer_action), buffer_action

    # ------------------------------------------------------------------ data checks
    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos) -> None:
        if not np.all(np.isfinite(reward)):
            raise ValueError(f"the environment returned a non-finite reward {reward!r} at step {self.num_timesteps}")
        if isinstance(new_obs, np.ndarray) and new_obs.dtype.kind == "f" and not np.all(np.isfinite(new_obs)):
            raise ValueError(f"the environment returned an observation with NaN or inf at step {self.num_timesteps}")
        if self._exploration_noise is not None and dones[0]:
            self._exploration_noise.reset()  # each episode explores with a sequence of its own
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    # ------------------------------------------------------------------ training
    def _autocast(self):
        return th.autocast(device_type=self.device.type, dtype=th.bfloat16, enabled=self.use_bf16)

    def _q_autocast(self):
        """The Q networks' precision: bf16 with the encoders unless ``fp32_q_heads``."""
        return th.autocast(device_type=self.device.type, dtype=th.bfloat16, enabled=self.use_bf16 and not self.fp32_q_heads)

    def _set_learning_rates(self) -> None:
        """Schedule the actor and critic learning rates; the encoder group follows the critic unless encoder_lr is set."""
        lr = self.lr_schedule(self._current_progress_remaining)
        self.logger.record("train/learning_rate", lr)
        encoder_lr = self.policy.koopman_options["encoder_lr"]
        for group in self.actor.optimizer.param_groups:
            group["lr"] = lr
        q_group, encoder_group = self.critic.optimizer.param_groups
        q_group["lr"] = lr
        encoder_group["lr"] = lr if encoder_lr is None else encoder_lr

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """``gradient_steps`` gradient steps on batches from the replay buffer, as SAC's ``train``: the critic, the
        auxiliary losses, the actor and temperature, and the target EMAs.

        :param gradient_steps: the number of gradient steps.
        :param batch_size: samples per gradient step.
        """
        self.policy.set_training_mode(True)
        self._set_learning_rates()
        logs: dict[str, list[float]] = {}
        for _ in range(gradient_steps):
            for key, value in self._gradient_step(batch_size).items():
                logs.setdefault(key, []).append(value)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, values in logs.items():
            self.logger.record(key, float(np.mean(values)))
        self._record_koopman_diagnostics()

    def prediction_batch_size(self, batch_size: int) -> int:
        """How many samples of a batch get the H-step prediction loss (``prediction_batch_fraction``).

        :param batch_size: the batch size.
        """
        return max(1, round(batch_size * self.prediction_batch_fraction))

    def _encode(self, batch, bootstrap_index: th.Tensor | None = None) -> Encodings:
        """Encode each image of the batch once (see ``Encodings``).

        The prediction targets z_{t+1..t+H} are those of the first P = ``prediction_batch_size(B)``
        samples; every encoding but z_t comes from the key encoder. ``bootstrap_index`` (B,): the step
        n' of the critic target's o_{t+n'} in each sequence (None: 1, the one-step target); with n' = 1
        its encodings double as the first prediction targets.
        """
        observations = batch.observations
        batch_size = observations.shape[0]
        n_pred = self.prediction_batch_size(batch_size)
        dtype = th.bfloat16 if self.use_bf16 else th.float32
        # M crops of o_t (``critic_augmentations``): the first B rows serve every loss, the others the critic only; the
        # frames are repeated as a view (copied only for M > 1), the crop copies them once anyway
        current = observations[:, 0]
        repeated = current.expand(self.critic_augmentations, *current.shape).reshape(-1, *current.shape[1:])
        with part("cropping"):
            query_input = self.policy.augment(repeated, dtype)
        one_step = bootstrap_index is None or bool((bootstrap_index == 1).all())
        if one_step:
            bootstrap, later = observations[:, 1], observations[:n_pred, 2:]
        else:
            bootstrap = observations[th.arange(batch_size, device=observations.device), bootstrap_index]
            later = observations[:n_pred, 1:]
        key_images = [observations[:, 0], bootstrap, later.flatten(0, 1)]
        n_keys = sum(len(images) for images in key_images)  # the extra target crops of o_{t+n'} follow these rows
        key_images += [bootstrap] * (self.target_augmentations - 1)
        with part("cropping"):
            key_input = self.policy.augment(th.cat(key_images), dtype)
        encoder, key_encoder, head = self.policy.encoder, self.policy.key_encoder, self.policy.actor.koopman_head
        on_latent = self.policy.actor.head_input == "latent"
        spr = self.policy.self_predictive
        to_encoder = head is not None and (self.policy.prediction_trains_encoder or spr is not None)
        with self._autocast():
            with part("encoder forward"):
                if to_encoder:  # the predicted samples in a call of their own: L_pred's backward covers only them
                    predicted_trunk = encoder.trunk(query_input[:n_pred])
                    query_trunk = th.cat([predicted_trunk, encoder.trunk(query_input[n_pred:])])
                else:
                    query_trunk = encoder.trunk(query_input)
                critic_latents = encoder.project(query_trunk)
                latents, query_trunk = critic_latents[:batch_size], query_trunk[:batch_size]
                if head is not None:
                    head_input = latents if on_latent else query_trunk
                    actor_latents = head(head_input.detach()).float()
                    # y_t with grad into the encoder: the SPR-form loss's start, and L_pred's with prediction_trains_encoder
                    start = head(latents[:n_pred] if on_latent else predicted_trunk).float() if to_encoder else None
                    prediction_inputs = start if self.policy.prediction_trains_encoder else actor_latents[:n_pred].detach()
            with th.no_grad(), part("key-encoder passes"):
                key_trunk = key_encoder.trunk(key_input)
                key_latents = key_encoder.project(key_trunk)
                keys, extra_next = key_latents[:n_keys].float(), key_latents[n_keys:].float()
                if head is None:
                    koopman_keys, extra_koopman = keys[batch_size:], extra_next
                else:  # o_{t+n'}, o_{t+1..}, then the extra crops of o_{t+n'}
                    key_source = key_latents if on_latent else key_trunk  # what the head reads: o_t's rows first
                    head_source = key_source[batch_size:]
                    koopman_keys = head(head_source).float()
                    koopman_keys, extra_koopman = koopman_keys[:n_keys - batch_size], koopman_keys[n_keys - batch_size:]
                    head_source = head_source[:n_keys - batch_size]
                    if spr is not None:  # only the rows of the P predicted samples: o_{t+1} (one-step) and o_{t+2..}
                        first = n_pred if one_step else 0
                        spr_keys = spr.target_head(th.cat([head_source[:first], head_source[batch_size:]])).float()
                        # the key crop of o_t, for the change target
                        spr_start = spr.target_head(key_source[:n_pred]).float() if spr.target == "change" else None
        positives = keys[:batch_size]
        next_latents = th.cat([keys[batch_size : 2 * batch_size], extra_next])
        next_koopman = th.cat([koopman_keys[:batch_size], extra_koopman])
        targets = self._prediction_targets(koopman_keys, batch_size, n_pred, one_step)
        if head is None:
            return Encodings(latents, positives, next_latents, targets, None, next_koopman, latents[:n_pred],
                             critic_latents=critic_latents)
        spr_targets = self._prediction_targets(spr_keys, n_pred if one_step else 0, n_pred, one_step) if spr is not None else None
        return Encodings(latents, positives, next_latents, targets, actor_latents, next_koopman, prediction_inputs,
                         start if spr is not None else None, spr_targets, critic_latents, head_input.detach(),
                         spr_start if spr is not None else None)

    @staticmethod
    def _prediction_targets(keys: th.Tensor, first: int, n_pred: int, one_step: bool) -> th.Tensor:
        """z_{t+1..t+H} (P, H, d) of the first P samples from key-side encodings ``[o_{t+n'} (first rows), o_{t+k}
        (P x L)]`` (with the one-step target, o_{t+1} comes from the first block and the later frames o_{t+2..})."""
        later = keys[first:].reshape(n_pred, -1, keys.shape[-1])
        return th.cat([keys[:n_pred, None], later], dim=1) if one_step else later

    def _check_finite(self, name: str, value: th.Tensor) -> None:
        if not th.isfinite(value).all():
            raise FloatingPointError(
                f"RoboKoop: {name} became non-finite ({value.item()}) at gradient step {self._n_updates} "
                f"(timestep {self.num_timesteps}); the update was not applied and saved checkpoints are untouched"
            )

    def _entropy_coefficient(self) -> th.Tensor:
        if self.ent_coef_optimizer is not None:
            return th.exp(self.log_ent_coef.detach())
        return self.ent_coef_tensor

    def _critic_and_auxiliary_update(self, batch, goal=None) -> tuple[Encodings, dict[str, float]]:
        """Critic + auxiliary losses in one backward pass; returns the encodings for the actor.

        ``goal``: this step's goal latent (the goal image is encoded once per step).
        """
        with part("n-step returns"):
            returns = n_step_returns(batch.step_rewards, batch.step_dones, batch.mask, self.gamma, self.n_step)
        encodings = self._encode(batch, returns.bootstrap_index)
        latents, targets = encodings.latents, encodings.targets
        critic = self.policy.critic
        with part("critic target"):
            target_q = self._critic_target(encodings, returns, goal)
        with part("losses"):
            repeats = self.critic_augmentations
            with self._q_autocast():
                current_q = critic.q_values(encodings.critic_latents, batch.actions[:, 0].repeat(repeats, 1))
            target_q = target_q.repeat(repeats, 1)  # each crop of o_t against the same target: the mean over the M crops
            critic_loss = 0.5 * sum(F.mse_loss(q, target_q) for q in current_q)
            losses = {"train/critic_loss": critic_loss}
            if self.aux_callback is not None:
                n_pred = targets.shape[0]
                aux = self.aux_callback.losses(self.policy, latents, encodings.positives, batch.actions[:n_pred], targets,
                                               batch.mask[:n_pred], prediction_inputs=encodings.prediction_inputs,
                                               self_predictive_inputs=encodings.self_predictive_inputs,
                                               self_predictive_targets=encodings.self_predictive_targets,
                                               self_predictive_start_target=encodings.self_predictive_start_target)
                losses.update({f"train/{k}": v for k, v in aux.items()})
            total = sum(losses.values())
            for name, value in losses.items():
                self._check_finite(name, value)
            logs = {k: v.item() for k, v in losses.items()}
        if self._is_diagnostic_step():
            with part("diagnostics"):
                logs.update(self._encoder_gradient_norms(losses))
                logs.update(self._q_scale(current_q))
        if self.policy.auxiliary_optimizer is not None:
            self._step_per_loss(losses)
        else:
            critic.optimizer.zero_grad()
            self.policy.koopman_optimizer.zero_grad()
            with part("backward: joint"):
                total.backward()
            with part("Adam: critic"):
                critic.optimizer.step()
            if "train/prediction_loss" in losses:
                with part("Adam: prediction"):
                    self.policy.koopman_optimizer.step()
        return encodings, logs

    def _step_per_loss(self, losses: dict[str, th.Tensor]) -> None:
        """``encoder_updates="per_loss"``: each loss steps the parameters it trains through its own Adam (CURL's
        routing): the critic loss the Q networks and the encoder (``critic.optimizer``); the contrastive loss the
        encoder and W (``auxiliary_optimizer``); the prediction loss the dynamics (``koopman_optimizer``). L_pred's
        encoder gradient, where it has one, goes with the contrastive loss's, or with ``prediction_trains_encoder``
        through ``koopman_optimizer``'s encoder group; the SPR-form loss steps the encoder, its projection and
        predictor through ``self_predictive_optimizer``. Every gradient is taken before any step (each step changes
        the encoder in place) and only for the parameters its optimiser holds (not the actor's head)."""
        prediction = losses.get("train/prediction_loss")
        self_predictive = losses.get("train/self_predictive_loss")
        own_adam = self.policy.prediction_trains_encoder
        auxiliary = [value for name, value in losses.items()
                     if name not in ("train/critic_loss", "train/self_predictive_loss")
                     and not (own_adam and name == "train/prediction_loss")]
        steps = [("contrastive", sum(auxiliary), self.policy.auxiliary_optimizer)] if auxiliary else []
        steps.append(("critic", losses["train/critic_loss"], self.policy.critic.optimizer))  # after: the order the steps had before
        if prediction is not None:
            steps.append(("prediction", prediction, self.policy.koopman_optimizer))
        if self_predictive is not None:
            steps.append(("SPR", self_predictive, self.policy.self_predictive_optimizer))
        gradients = []
        for i, (name, loss, optimizer) in enumerate(steps):
            params = [p for group in optimizer.param_groups for p in group["params"]]
            for param in params:
                param.grad = None
            # backward, not autograd.grad: accumulation gives each .grad its parameter's memory layout, which the
            # fused Adam kernel assumes (autograd.grad may return a transposed view: Adam then steps the wrong entries)
            with part(f"backward: {name}"):
                loss.backward(inputs=params, retain_graph=i < len(steps) - 1)
            gradients.append((params, [param.grad for param in params]))
        for (params, grads), (name, _, optimizer) in zip(gradients, steps, strict=True):
            for param, grad in zip(params, grads, strict=True):
                param.grad = grad
            with part(f"Adam: {name}"):
                optimizer.step()

    def _critic_target(self, encodings: Encodings, returns: NStepReturns, goal=None) -> th.Tensor:
        """``G_t + gamma^n' (1 - d) (min_i Q_targ,i(z_{t+n'}, u') - alpha log pi(u' | y_{t+n'}))``, u' sampled; no
        bootstrap at a termination (``returns``: ``n_step_returns`` of the batch). With K crops of o_{t+n'}
        (``target_augmentations``), the soft value is averaged over them, each with its own u' (DrQ's eq. 3)."""
        actor = self.policy.actor
        with th.no_grad():
            next_actions, next_log_prob = actor.action_log_prob_from_features(encodings.next_koopman, actor.lqr_gains(goal))
            with self._q_autocast():
                next_q = th.cat(self.policy.critic_target.q_values(encodings.next_latents, next_actions), dim=1)
            next_q = next_q.min(dim=1, keepdim=True).values - self._entropy_coefficient() * next_log_prob.reshape(-1, 1)
            next_q = next_q.reshape(self.target_augmentations, -1, 1).mean(dim=0)
            return returns.returns + returns.discounts * next_q

    def _is_diagnostic_step(self) -> bool:
        return self._n_updates % self.diagnostics_interval == 0

    def _encoder_gradient_norms(self, losses: dict[str, th.Tensor]) -> dict[str, float]:
        """Each loss's gradient norm at the encoder's last linear layer (``encoder_grad_<loss>``) and at its trunk's
        last layer (``trunk_grad_<loss>``, which L_pred also reaches through the actor's head with
        ``prediction_trains_encoder``): which loss shapes the representation."""
        encoder = self.policy.encoder
        weights = {"encoder_grad": encoder.output_layer.weight, "trunk_grad": encoder.trunk_output_layer.weight}
        out = {}
        for name, loss in losses.items():  # one backward pass per loss reaches both layers
            grads = th.autograd.grad(loss, list(weights.values()), retain_graph=True, allow_unused=True)
            for prefix, grad in zip(weights, grads, strict=True):
                out[f"diagnostics/{prefix}_{name.split('/')[-1]}"] = 0.0 if grad is None else grad.norm().item()
        return out

    @staticmethod
    def _q_scale(current_q: tuple[th.Tensor, ...]) -> dict[str, float]:
        """The scale of the critic: the twins' mean Q over the batch (``q_value_mean``) and its std across the batch
        (``q_value_spread``). The critic loss and its pull on the encoder grow with Q, so a task whose returns are
        small per step gives the auxiliary losses a larger share of the encoder's gradient."""
        with th.no_grad():
            q = th.cat(current_q, dim=1).float().mean(dim=1)
        return {"diagnostics/q_value_mean": q.mean().item(), "diagnostics/q_value_spread": q.std().item()}

    def _actor_diagnostics(self, latents: th.Tensor, gains, critic_latents: th.Tensor,
                           head_inputs: th.Tensor | None = None) -> dict[str, float]:
        """What explains the actor's learning: the LQR gain and B, the state-dependent spread of the
        pre-tanh mean over the batch against the exploration std it competes with, and how much the
        actor's latent varies over the batch beside the critic's (an own head that has not learned
        the state gives a near-constant latent, hence a near-constant action). With the head's inputs, also how
        much of the head's output before its LayerNorm is the same for every frame (``constant_share``)."""
        actor = self.policy.actor
        with th.no_grad():
            mean = actor.mean_from_features(latents, gains)
            out = {"diagnostics/mean_spread": mean.std(dim=0).mean().item(), "diagnostics/mean_abs": mean.abs().mean().item(),
                   "diagnostics/exploration_std": actor.log_std_from_features(latents).exp().mean().item(),
                   "diagnostics/actor_latent_spread": latents.std(dim=0).mean().item(),
                   "diagnostics/critic_latent_spread": critic_latents.std(dim=0).mean().item()}
            if actor.koopman_head is not None and head_inputs is not None:
                out["diagnostics/actor_head_constant_share"] = constant_share(actor.koopman_head[:-1](head_inputs.float()))
            if gains is not None:
                _, b = actor.dynamics.linear_system()
                out.update({"diagnostics/gain_norm": gains[0].norm().item(), "diagnostics/b_norm": b.norm().item()})
        return out

    def _actor_and_entropy_update(self, encodings: Encodings, goal=None) -> dict[str, float]:
        """Actor loss on the detached encoder (trains Koopman, Q, R, goal, std and the own head), then the temperature."""
        actor, critic = self.policy.actor, self.policy.critic
        with part("LQR solve"):
            gains = actor.lqr_gains(goal)
        with part("actor forward"):
            critic_latents = encodings.latents.detach().float()
            latents = critic_latents if encodings.actor_latents is None else encodings.actor_latents
            if self.policy.koopman_options["self_predictive_head"]:  # the SPR step has moved the head since the encodings
                with self._autocast():
                    latents = actor.koopman_head(encodings.actor_head_inputs).float()
            actions, log_prob = actor.action_log_prob_from_features(latents, gains)
            log_prob = log_prob.reshape(-1, 1)
            with self._q_autocast():
                q_pi = th.cat(critic.q_values(critic_latents, actions), dim=1).min(dim=1, keepdim=True).values
            actor_loss = (self._entropy_coefficient() * log_prob - q_pi).mean()
            self._check_finite("actor_loss", actor_loss)
        logs = {}
        if self._is_diagnostic_step():
            with part("diagnostics"):
                logs = self._actor_diagnostics(latents, gains, critic_latents, encodings.actor_head_inputs)
        actor.optimizer.zero_grad()
        # only the actor's parameters: the Q networks' weight gradients (discarded by the critic's next zero_grad) are
        # not computed at all
        with part("backward: actor"):
            actor_loss.backward(inputs=[p for group in actor.optimizer.param_groups for p in group["params"]])
        with part("Adam: actor"):
            actor.optimizer.step()
        logs.update({"train/actor_loss": actor_loss.item(), "train/ent_coef": self._entropy_coefficient().item()})
        if self.ent_coef_optimizer is not None:
            with part("temperature"):
                ent_coef_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
                self._check_finite("ent_coef_loss", ent_coef_loss)
                self.ent_coef_optimizer.zero_grad()
                ent_coef_loss.backward()
                self.ent_coef_optimizer.step()
                logs["train/ent_coef_loss"] = ent_coef_loss.item()
        return logs

    def _gradient_step(self, batch_size: int) -> dict[str, float]:
        with part("replay sampling"):
            batch = self.replay_buffer.sample_sequences(batch_size, self.koopman_horizon, env=self._vec_normalize_env)
        with part("goal latent"):
            goal = self.policy.actor.goal()
        encodings, logs = self._critic_and_auxiliary_update(batch, goal)
        if self._n_updates % self.actor_update_freq == 0:
            logs.update(self._actor_and_entropy_update(encodings, goal))
        if self._n_updates % self.target_update_interval == 0:
            with part("target EMAs"):
                soft_update(self.critic.q_parameters(), self.critic_target.q_parameters(), self.tau)
                soft_update(self.policy.encoder.parameters(), self.policy.key_encoder.parameters(), self.encoder_tau)
                if self.policy.self_predictive is not None:
                    soft_update(*self.policy.self_predictive.ema_pairs(self.policy.actor.koopman_head), self.encoder_tau)
        self._n_updates += 1
        return logs

    def closed_loop_spectral_radius(self) -> float:
        """The largest eigenvalue modulus of A - B K for the current dynamics, costs and goal (below 1: the LQR's
        closed loop contracts)."""
        if not hasattr(self.policy.actor.dynamics, "linear_system"):
            raise ValueError("closed_loop_spectral_radius needs linear latent dynamics (dynamics 'spectral' or 'dense'), "
                             f"got dynamics={self.policy.koopman_options['dynamics']!r}")
        a, b, gain = self.policy.actor.closed_loop()
        return float(np.abs(np.linalg.eigvals((a - b @ gain).double().cpu().numpy())).max())

    def _record_koopman_diagnostics(self) -> None:
        dynamics = self.policy.actor.dynamics
        if hasattr(dynamics, "mu"):
            with th.no_grad():
                mu = dynamics.mu
                self.logger.record("koopman/dt", dynamics.dt.item())
                self.logger.record("koopman/mu_min", mu.min().item())
                self.logger.record("koopman/mu_max", mu.max().item())
        lqr = self.policy.actor.lqr
        self.logger.record("koopman/q_mean", lqr.q.mean().item())
        self.logger.record("koopman/r_mean", lqr.r.mean().item())
        if self._n_updates % self.diagnostics_interval < max(1, self.gradient_steps) and hasattr(dynamics, "linear_system"):
            radius = self.closed_loop_spectral_radius()
            if not np.isfinite(radius):
                warnings.warn(f"closed-loop spectral radius is not finite at update {self._n_updates}")
            self.logger.record("koopman/closed_loop_spectral_radius", radius)
