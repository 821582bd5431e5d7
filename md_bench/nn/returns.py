"""Lambda-returns over an imagined trajectory (DreamerV3 Sec. 2, Eq. 7; TD(lambda) of Sutton & Barto 12.1)."""

from __future__ import annotations

import torch

__all__ = ["lambda_return"]


def lambda_return(reward: torch.Tensor, value: torch.Tensor, cont: torch.Tensor, discount: float,
                  lam: float) -> torch.Tensor:
    """R_t = r_t + discount * c_t * ((1 - lam) * v_{t+1} + lam * R_{t+1}), bootstrapped with R_H = v_H.

    Time runs along dim 0 over H transitions: ``reward[t]`` and ``cont[t]`` belong to the transition
    s_t -> s_{t+1} (the reward and continue flag predicted at s_{t+1}), ``value`` has H + 1 entries v_0..v_H.
    Returns [H, ...] for the states s_0..s_{H-1}. A zero continue flag cuts the bootstrap after the reward.
    """
    horizon = reward.shape[0]
    assert value.shape[0] == horizon + 1 and cont.shape[0] == horizon, (reward.shape, value.shape, cont.shape)
    disc = discount * cont
    interm = reward + disc * (1.0 - lam) * value[1:]
    out = []
    last = value[-1]
    for t in reversed(range(horizon)):
        last = interm[t] + disc[t] * lam * last
        out.append(last)
    return torch.stack(out[::-1])
