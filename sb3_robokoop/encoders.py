"""Encoders (pixels or states -> the real view of the complex Koopman latent) and the contrastive head.

The CNN is CURL's: a 3x3 stride-2 convolution, then ``num_layers - 1`` 3x3 stride-1
convolutions of ``num_filters`` channels with ReLU, a linear layer to ``features_dim``
and a LayerNorm. ``conv_strides`` can downsample later layers too: a second stride-2
layer divides the work of the three later convolutions by about four (the layers at full
resolution are most of a CPU step). ``features_dim = 2n``: its first half is read as the real parts and its
second half as the imaginary parts of n complex Koopman modes.

Both encoders split into ``trunk`` (convolutions, or the hidden layers) and ``project`` (the
head: Linear + LayerNorm), so an actor can own a head on the detached trunk features
(``actor_features="own_head"``, CURL's and To-KPM's routing). ``make_head`` builds that head, with
ReLU hidden layers before its Linear where asked (``latent_head``).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from sb3_robokoop.augment import center_crop
from sb3_robokoop.validation import check_int


class RunningCentre(nn.Module):
    """Centres its inputs (B, d) over the batch: a BatchNorm that only subtracts the mean.

    The trunk's ReLU features share a large mean that a linear layer maps to one vector for every frame; before a
    LayerNorm it outweighs the frames' differences, so the latent after it barely varies between frames (an actor
    head's ``constant_share`` near 1). Centring the input first leaves the linear layer only the differences (and its
    bias). As in BatchNorm, a batch in training mode is centred on its own mean, through which the gradient passes,
    so no loss can move the latent by the features' common part; a batch under autograd also folds its mean into a
    running mean (``momentum`` per batch, the first batch sets it), which centres a single input and every input in
    eval mode: acting, and a goal frame. A buffer, saved and loaded with the model.

    :param num_features: the width d of the inputs.
    :param momentum: the weight of each new batch's mean in the running mean (BatchNorm's default, 0.1).
    """

    def __init__(self, num_features: int, momentum: float = 0.1) -> None:
        super().__init__()
        if not 0.0 < momentum <= 1.0:
            raise ValueError(f"momentum must be in (0, 1], got {momentum!r}")
        self.momentum = momentum
        self.register_buffer("running_mean", th.zeros(num_features))
        self.register_buffer("initialised", th.zeros((), dtype=th.bool))

    def forward(self, inputs: th.Tensor) -> th.Tensor:
        """``inputs`` less their batch mean (training mode, more than one input), else less the running mean.

        :param inputs: the features (B, d).
        """
        if not (self.training and inputs.shape[0] > 1):
            return inputs - self.running_mean
        batch_mean = inputs.mean(dim=0)
        if th.is_grad_enabled():
            with th.no_grad():
                if bool(self.initialised):
                    self.running_mean.lerp_(batch_mean.float(), self.momentum)
                else:
                    self.running_mean.copy_(batch_mean.float())
                    self.initialised.fill_(True)
        return inputs - batch_mean


def latent_head(in_features: int, features_dim: int, hidden_dims: tuple[int, ...] = (),
                centre_input: bool = False) -> nn.Sequential:
    """Linear + LayerNorm to the ``features_dim`` reals of the latent, after ReLU hidden layers of ``hidden_dims``.

    Without hidden layers it is CURL's head. With them, an actor's own head lifts the trunk features nonlinearly
    before the LayerNorm: an LQR acting on that latent then controls through a learned nonlinear observable of the
    trunk, where a plain Linear + LayerNorm leaves its mean ``-K y + k`` nearly linear in the trunk features.

    :param in_features: the width of the input features.
    :param features_dim: the number of reals of the latent (2n for n complex modes).
    :param hidden_dims: widths of the ReLU hidden layers before the linear layer (empty: none).
    :param centre_input: centre the inputs on their batch's mean first (``RunningCentre``).
    """
    layers: list[nn.Module] = [RunningCentre(in_features)] if centre_input else []
    for width in hidden_dims:
        layers += [nn.Linear(in_features, width), nn.ReLU()]
        in_features = width
    return nn.Sequential(*layers, nn.Linear(in_features, features_dim), nn.LayerNorm(features_dim))


class KoopmanCnnEncoder(BaseFeaturesExtractor):
    """CURL conv encoder for channel-first stacked frames ``(3 * frame_stack, H, W)``.

    Takes images in [0, 1] (SB3's ``preprocess_obs``) at any size >= ``crop_size``; images
    larger than the crop are centre-cropped, so ``predict`` accepts the env's frames as
    they are while training feeds random crops.

    :param features_dim: size of the real latent, 2 x the number of complex modes.
    :param crop_size: side of the square crop the convolutions are built for.
    :param frame_stack: number of stacked RGB frames the first layer expects.
    :param channels_last: use the channels-last memory format (faster convolutions on CPU).
    :param conv_strides: the stride of each of the ``num_layers`` convolutions (default: CURL's 2, then 1s).
    :param observation_space: the ``Box`` of stacked uint8 frames ``(3 * frame_stack, H, W)``.
    :param num_layers: the number of 3x3 convolutions (4).
    :param num_filters: the filters of each convolution (32).
    """

    def __init__(self, observation_space: gym.spaces.Box, features_dim: int = 256, num_layers: int = 4,
                 num_filters: int = 32, crop_size: int = 84, frame_stack: int = 3, channels_last: bool = False,
                 conv_strides: tuple[int, ...] | list[int] | None = None) -> None:
        super().__init__(observation_space, features_dim)
        shape = observation_space.shape
        if len(shape) != 3:
            raise ValueError(f"CnnPolicy needs image observations (C, H, W), got shape {shape}")
        channels, height, width = shape
        if channels != 3 * frame_stack:
            raise ValueError(
                f"the encoder is built for frame_stack={frame_stack} RGB frames ({3 * frame_stack} channels), but observations "
                f"have {channels} channels: wrap the env in VecFrameStack(env, {frame_stack}) or set frame_stack={channels // 3}"
            )
        if min(height, width) < crop_size:
            raise ValueError(f"images of {height}x{width} are smaller than crop_size={crop_size}; allowed: crop_size <= "
                             f"{min(height, width)}")
        if features_dim % 2:
            raise ValueError(f"features_dim must be even (real and imaginary halves), got {features_dim}")
        self.crop_size, self.frame_stack, self.channels_last = crop_size, frame_stack, channels_last
        self.conv_strides = self._check_strides(conv_strides, num_layers, crop_size)
        layers: list[nn.Module] = []
        for i, stride in enumerate(self.conv_strides):
            # in place: a convolution keeps its input, not its output, for its backward pass, so the gradients are the
            # same bit for bit and a copy per layer is saved (docs/performance.md)
            layers += [nn.Conv2d(channels if i == 0 else num_filters, num_filters, 3, stride=stride), nn.ReLU(inplace=True)]
        self.convs = nn.Sequential(*layers, nn.Flatten())
        with th.no_grad():
            n_flat = self.convs(th.zeros(1, channels, crop_size, crop_size)).shape[1]
        self.head = latent_head(n_flat, features_dim)
        if channels_last:
            self.convs.to(memory_format=th.channels_last)

    @staticmethod
    def _check_strides(conv_strides, num_layers: int, crop_size: int) -> tuple[int, ...]:
        """``conv_strides`` as a tuple of ``num_layers`` positive ints that leave a feature map of at least 1 x 1."""
        if conv_strides is None:
            return (2,) + (1,) * (num_layers - 1)
        strides = tuple(conv_strides)
        if len(strides) != num_layers:
            raise ValueError(f"conv_strides must be {num_layers} positive integers (one per layer, num_layers={num_layers}), "
                             f"got {conv_strides!r}")
        strides = tuple(check_int(f"conv_strides[{i}]", stride) for i, stride in enumerate(strides))
        size = crop_size
        for stride in strides:
            size = (size - 3) // stride + 1
        if size < 1:
            raise ValueError(f"conv_strides={strides} leave no feature map of a {crop_size} px crop; allowed: strides whose "
                             f"3x3 convolutions keep at least one pixel")
        return strides

    @property
    def output_layer(self) -> nn.Linear:
        """The linear layer before the LayerNorm, where the diagnostics measure each loss's gradient."""
        return self.head[0]

    @property
    def trunk_output_layer(self) -> nn.Conv2d:
        """The last convolution: where a loss that reaches the encoder through the actor's head shows."""
        return [layer for layer in self.convs if isinstance(layer, nn.Conv2d)][-1]

    def trunk(self, observations: th.Tensor) -> th.Tensor:
        """The flattened convolution features, before the head (where CURL detaches its actor).

        :param observations: float frames (B, 3 * frame_stack, crop, crop) in [0, 1].
        """
        x = center_crop(observations, self.crop_size)
        if self.channels_last:
            x = x.contiguous(memory_format=th.channels_last)
        return self.convs(x)

    def project(self, trunk_features: th.Tensor) -> th.Tensor:
        """The latent (B, features_dim) of trunk features: the head (linear layer and LayerNorm).

        :param trunk_features: the output of ``trunk``.
        """
        return self.head(trunk_features)

    def make_head(self, hidden_dims: tuple[int, ...] = (), centre_input: bool = False) -> nn.Sequential:
        """A new, independently initialised head on the trunk for the actor's own latent (``latent_head``).

        :param hidden_dims: widths of ReLU hidden layers before the head's linear layer.
        :param centre_input: centre the trunk features on their batch's mean first (``RunningCentre``).
        """
        return latent_head(self.head[0].in_features, self.features_dim, hidden_dims, centre_input)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        """The latent of float frames: ``project(trunk(observations))``.

        :param observations: float frames (B, 3 * frame_stack, crop, crop) in [0, 1].
        """
        return self.project(self.trunk(observations))


class KoopmanMlpEncoder(BaseFeaturesExtractor):
    """MLP encoder for state vectors: two ReLU layers, a linear layer to ``features_dim``, LayerNorm.

    :param observation_space: the ``Box`` of state vectors.
    :param features_dim: the number of reals of the latent.
    :param hidden_dim: the width of the two ReLU layers.
    """

    def __init__(self, observation_space: gym.spaces.Box, features_dim: int = 256, hidden_dim: int = 256) -> None:
        super().__init__(observation_space, features_dim)
        if len(observation_space.shape) != 1:
            raise ValueError(f"MlpPolicy needs flat vector observations, got shape {observation_space.shape}; use CnnPolicy for images")
        if features_dim % 2:
            raise ValueError(f"features_dim must be even (real and imaginary halves), got {features_dim}")
        n_in = int(np.prod(observation_space.shape))
        self.net = nn.Sequential(nn.Linear(n_in, hidden_dim), nn.ReLU(), nn.Linear(hidden_dim, hidden_dim), nn.ReLU(),
                                 nn.Linear(hidden_dim, features_dim), nn.LayerNorm(features_dim))

    @property
    def output_layer(self) -> nn.Linear:
        """The linear layer before the LayerNorm, where the diagnostics measure each loss's gradient."""
        return self.net[-2]

    @property
    def trunk_output_layer(self) -> nn.Linear:
        """The last hidden layer: where a loss that reaches the encoder through the actor's head shows."""
        return self.net[-4]

    def trunk(self, observations: th.Tensor) -> th.Tensor:
        """The hidden ReLU features, before the head.

        :param observations: state vectors (B, d).
        """
        return self.net[:-2](observations.float())

    def project(self, trunk_features: th.Tensor) -> th.Tensor:
        """The latent (B, features_dim) of trunk features: the linear layer and LayerNorm.

        :param trunk_features: the output of ``trunk``.
        """
        return self.net[-2:](trunk_features)

    def make_head(self, hidden_dims: tuple[int, ...] = (), centre_input: bool = False) -> nn.Sequential:
        """A new, independently initialised head on the trunk for the actor's own latent (``latent_head``).

        :param hidden_dims: widths of ReLU hidden layers before the head's linear layer.
        :param centre_input: centre the trunk features on their batch's mean first (``RunningCentre``).
        """
        return latent_head(self.net[-2].in_features, self.features_dim, hidden_dims, centre_input)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        """The latent of state vectors: ``project(trunk(observations))``.

        :param observations: state vectors (B, d).
        """
        return self.project(self.trunk(observations))


class ContrastiveHead(nn.Module):
    """Bilinear InfoNCE (CURL): ``logits_ij = q_i^T W k_j``, cross-entropy against the diagonal.

    The paper's L_cst: each anchor's positive is the key encoding of another crop of the
    same observation; the rest of the batch are its negatives.

    :param features_dim: the width of the queries and keys.
    """

    def __init__(self, features_dim: int) -> None:
        super().__init__()
        self.W = nn.Parameter(th.rand(features_dim, features_dim))

    def loss(self, queries: th.Tensor, keys: th.Tensor) -> th.Tensor:
        """InfoNCE of each query against every key, its own key (the same index) the positive.

        :param queries: the online encodings (B, d).
        :param keys: the key encoder's encodings of another crop of the same frames (B, d).
        """
        logits = queries.float() @ self.W @ keys.float().detach().transpose(0, 1)
        logits = logits - logits.max(dim=1, keepdim=True).values
        return F.cross_entropy(logits, th.arange(logits.shape[0], device=logits.device))
