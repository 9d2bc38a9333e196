"""n-step returns for the critic target, from the sequences the replay buffer samples anyway.

For a sampled o_t with the rewards r_t .. r_{t+H-1} that follow it::

    G_t = sum_{k < n'} gamma^k r_{t+k},   target = G_t + gamma^n' (1 - d) (min_i Q_targ,i(z_{t+n'}, u') - alpha log pi(u'))

n' = min(n, the steps left in the episode): the sum stops at a termination (d = 1: no
bootstrap) or at a timeout (d = 0: bootstrap from the episode's last observation). n = 1 is
SAC's one-step target. As in DrQ-v2's n-step DDPG, the entropy bonus enters only through the
bootstrap at t + n', not at the steps in between, and the n - 1 intermediate actions are those of
the behaviour policy (an uncorrected off-policy return, the usual trade of bias for a faster
spread of reward).
"""

from __future__ import annotations

from typing import NamedTuple

import torch as th


class NStepReturns(NamedTuple):
    """``returns`` G_t (B, 1); ``discounts`` gamma^n' (1 - d) (B, 1); ``bootstrap_index`` n' (B,), the step of o_{t+n'}."""

    returns: th.Tensor
    discounts: th.Tensor
    bootstrap_index: th.Tensor


def n_step_returns(step_rewards: th.Tensor, step_terminations: th.Tensor, mask: th.Tensor, gamma: float, n_step: int
                   ) -> NStepReturns:
    """n-step returns of a batch of sequences.

    :param step_rewards: r_{t+k} (B, H) for k < H.
    :param step_terminations: 1 where transition t+k terminated the episode (B, H); timeouts are 0.
    :param mask: 1 where o_{t+k+1} follows o_t in the same episode (B, H), monotone (the buffer's ``mask``).
    :param gamma: discount.
    :param n_step: n, 1 <= n <= H.
    """
    horizon = step_rewards.shape[1]
    if not 1 <= n_step <= horizon:
        raise ValueError(f"n_step must be in [1, {horizon}] (the sampled horizon), got {n_step!r}")
    valid = mask[:, :n_step]
    steps = valid.sum(dim=1).long().clamp(min=1)  # o_{t+1} always exists for a sampled transition
    powers = gamma ** th.arange(n_step, dtype=step_rewards.dtype, device=step_rewards.device)
    returns = (step_rewards[:, :n_step] * valid * powers).sum(dim=1, keepdim=True)
    terminated = step_terminations.gather(1, (steps - 1).unsqueeze(1))
    discounts = (gamma ** steps.to(step_rewards.dtype)).unsqueeze(1) * (1.0 - terminated)
    return NStepReturns(returns, discounts, steps)
