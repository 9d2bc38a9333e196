"""Weight initialisation schemes for the encoder, the actor's head and the Q networks.

``"default"`` keeps PyTorch's layer initialisation (Kaiming-uniform weights and biases), which this
package used until the scheme became a choice. ``"orthogonal"`` is the scheme of SAC-AE, CURL and
DrQ: every Linear gets an orthogonal weight and a zero bias; every square-kernel convolution gets
a *delta-orthogonal* kernel (Xiao et al., 2018): zero except its centre tap, an orthogonal matrix
scaled by ReLU's gain sqrt(2), so at initialisation each convolution passes its input through an
orthogonal channel mixing and the activations keep their scale through the depth of the trunk.
LayerNorms keep their unit scale and zero shift.
"""

from __future__ import annotations

import torch as th
from torch import nn

WEIGHT_INITS = ("default", "orthogonal")


@th.no_grad()
def orthogonal_init_(module: nn.Module) -> nn.Module:
    """Re-initialise every Linear and Conv2d inside ``module`` in place (see the module docstring); returns it.

    :param module: the network to re-initialise.
    """
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            nn.init.orthogonal_(layer.weight)
            if layer.bias is not None:
                layer.bias.zero_()
        elif isinstance(layer, nn.Conv2d):
            out_channels, in_channels, height, width = layer.weight.shape
            if height != width or height % 2 == 0:
                raise ValueError(f"delta-orthogonal initialisation needs an odd square kernel, got {height}x{width}")
            centre = th.empty(out_channels, in_channels, dtype=layer.weight.dtype, device=layer.weight.device)
            nn.init.orthogonal_(centre, gain=nn.init.calculate_gain("relu"))
            layer.weight.zero_()
            layer.weight[:, :, height // 2, width // 2] = centre
            if layer.bias is not None:
                layer.bias.zero_()
    return module
