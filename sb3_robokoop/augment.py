"""Data augmentation: random and centre crops of image batches, multiplicative noise for states."""

from __future__ import annotations

import torch as th


def random_crop(images: th.Tensor, size: int, generator: th.Generator | None = None) -> th.Tensor:
    """An independent random ``size x size`` crop of each image of a (B, C, H, W) batch (any dtype).

    Each crop is a strided slice copied into one preallocated tensor: on ``uint8`` frames
    this is several times faster than a gather with index tensors, and it keeps the
    conversion to floats for after the crop, on fewer pixels.

    :param images: the (B, C, H, W) batch.
    :param size: the crop's side in pixels, at most H and W.
    :param generator: the random generator of the offsets (None: torch's global one).
    """
    batch, channels, height, width = images.shape
    if height == size and width == size:
        return images
    top = th.randint(0, height - size + 1, (batch,), generator=generator).tolist()
    left = th.randint(0, width - size + 1, (batch,), generator=generator).tolist()
    out = th.empty((batch, channels, size, size), dtype=images.dtype, device=images.device)
    for i, (row, col) in enumerate(zip(top, left)):
        out[i] = images[i, :, row : row + size, col : col + size]
    return out


def center_crop(images: th.Tensor, size: int) -> th.Tensor:
    """The centred ``size x size`` crop of a (..., H, W) batch (identity if already that size).

    :param images: the (..., H, W) batch.
    :param size: the crop's side in pixels, at most H and W.
    """
    height, width = images.shape[-2:]
    top, left = (height - size) // 2, (width - size) // 2
    return images[..., top : top + size, left : left + size]


def multiplicative_noise(states: th.Tensor, scale: float, generator: th.Generator | None = None) -> th.Tensor:
    """``s * (1 + scale * N(0, 1))``: the small multiplicative noise the dense-Koopman code uses for state inputs.

    :param states: the state batch.
    :param scale: the noise's standard deviation, relative to each value.
    :param generator: the random generator of the noise (None: torch's global one).
    """
    noise = th.randn(states.shape, generator=generator, device=states.device)
    return states * (1.0 + scale * noise)
