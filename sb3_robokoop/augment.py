"""Data augmentation: random and centre crops of image batches, multiplicative noise for states."""

from __future__ import annotations

import torch as th


def random_crop(images: th.Tensor, size: int, generator: th.Generator | None = None) -> th.Tensor:
    """An independent random ``size x size`` crop of each image of a (B, C, H, W) batch (any dtype).

    Done by one gather on precomputed row/column indices, so cropping stays cheap on
    ``uint8`` frames before they are converted to floats.
    """
    batch, _, height, width = images.shape
    if height == size and width == size:
        return images
    top = th.randint(0, height - size + 1, (batch,), generator=generator, device=images.device)
    left = th.randint(0, width - size + 1, (batch,), generator=generator, device=images.device)
    offsets = th.arange(size, device=images.device)
    rows = (top[:, None] + offsets)[:, None, :, None]  # (B, 1, size, 1)
    cols = (left[:, None] + offsets)[:, None, None, :]  # (B, 1, 1, size)
    batch_idx = th.arange(batch, device=images.device)[:, None, None, None]
    channel_idx = th.arange(images.shape[1], device=images.device)[None, :, None, None]
    return images[batch_idx, channel_idx, rows, cols]


def center_crop(images: th.Tensor, size: int) -> th.Tensor:
    """The centred ``size x size`` crop of a (..., H, W) batch (identity if already that size)."""
    height, width = images.shape[-2:]
    top, left = (height - size) // 2, (width - size) // 2
    return images[..., top : top + size, left : left + size]


def multiplicative_noise(states: th.Tensor, scale: float, generator: th.Generator | None = None) -> th.Tensor:
    """``s * (1 + scale * N(0, 1))``: the small multiplicative noise the dense-Koopman code uses for state inputs."""
    noise = th.randn(states.shape, generator=generator, device=states.device)
    return states * (1.0 + scale * noise)
