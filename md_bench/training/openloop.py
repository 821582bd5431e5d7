"""World-model open-loop predictions for pixel envs: observe a few frames, then imagine with the true actions.

The video stacks, per replay window, the true frames (top), the model's frames (middle: reconstructions
of the posterior for the ``context`` frames, then decoded prior states of ``rssm.img_step`` fed the
recorded actions) and the error ((model - true) / 2 + 128, bottom); windows sit side by side. This is
DreamerV3's ``report`` video, computed from ``agent.wm`` alone, so it works for every agent.
"""

from __future__ import annotations

import numpy as np
import torch

from md_bench.nn.rssm import LatentState

__all__ = ["openloop_frames"]


def _to_uint8(pred: torch.Tensor) -> np.ndarray:
    """Decoder output in [-0.5, 0.5] (x / 255 - 0.5) -> uint8 pixels."""
    return ((pred.float() + 0.5) * 255.0).round().clamp(0, 255).to(torch.uint8).cpu().numpy()


@torch.no_grad()
def openloop_frames(wm, batch: dict[str, torch.Tensor], context: int, seed: int = 0) -> np.ndarray:
    """Frames [T, 3H, B*W, 3] uint8 from a replay batch [B, T] of uint8 images (T > context).

    Runs in a forked torch RNG seeded with ``seed``: the latent samples are reproducible and training's
    RNG is left where it was.
    """
    obs = batch["obs"]
    assert obs.ndim == 5 and obs.dtype == torch.uint8 and obs.shape[-1] == 3, (
        f"open-loop videos need uint8 images [B, T, H, W, 3], got {obs.dtype} {tuple(obs.shape)}"
    )
    size, length = obs.shape[:2]
    assert 0 < context < length, f"context {context} must be in [1, T) for windows of T = {length}"
    devices = [obs.device] if obs.device.type == "cuda" else []
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(seed)
        post, _, _ = wm.observe({k: v[:, :context] for k, v in batch.items()})
        recon = wm.decode(post).pred()  # [B, C, H, W, 3]
        action = wm.action_input(batch["action"])  # a_t at o_t; the step into o_t is fed a_{t-1}
        state = post.map(lambda x: x[:, -1])
        imagined = []
        for t in range(context, length):
            state = wm.rssm.img_step(state, action[:, t - 1])
            imagined.append(state)
        openl = wm.decode(LatentState.stack(imagined, 1)).pred()  # [B, T - C, H, W, 3]
    model = _to_uint8(torch.cat([recon, openl], 1))
    true = obs.cpu().numpy()
    error = ((model.astype(np.int16) - true.astype(np.int16)) // 2 + 128).clip(0, 255).astype(np.uint8)
    stacked = np.concatenate([true, model, error], axis=2)  # [B, T, 3H, W, 3]
    return np.concatenate(list(stacked), axis=2)  # [T, 3H, B*W, 3]
