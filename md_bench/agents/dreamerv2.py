"""DreamerV2 (Hafner et al. 2021, danijar/dreamerv2, its DMC settings) on the shared backbone.

The update is DreamerV3's (world-model step on the replay batch, then one actor and one critic step on a
15-step imagination from all B x T posterior states), so the agent is :class:`DreamerV3` with another
configuration. Everything V2 does differently is a config value of the shared modules
(docs/baselines.md lists each with its source):

- world model: 32 x 32 categoricals without unimix, deter = hidden = 200, zero initial state, ELU layers
  without LayerNorm (the GRU keeps its LayerNorm), no action scaling; CNN depth 48 with unpadded ("valid")
  convs, the decoder from a 1 x 1 x 1536 grid with kernels 5, 5, 6, 6; Normal(mu, 1) likelihoods for the
  image and the reward head (V2's ``dist: mse`` is ``tfd.Normal(out, 1.0)``; MSE vector decoder, no symlog,
  no two-hot), loss scales 1, no continue head on DMC;
- KL balancing 0.8: loss = 0.8 max(mean KL(sg(post) || prior), 1) + 0.2 max(mean KL(post || sg(prior)), 1),
  i.e. ``kl.dyn_scale=0.8 rep_scale=0.2 free_mode=mean`` (V2's KL scale 1 and free nats 1 on the mean);
- actor-critic: TruncNormal(tanh mu, 2 sigmoid(x / 2) + 0.1) actor by dynamics backpropagation of
  -(lambda-return) (no baseline), entropy 1e-4; Normal(mu, 1) critic with a slow target copied every
  100 updates that also bootstraps the lambda-returns; no return normalisation; discount 0.99, lambda 0.95,
  horizon 15;
- Adam (eps 1e-5, clip 100, V2's weight decay 1e-6 per step) with lr 3e-4 (model), 8e-5 (actor, critic);
- run schedule (``V2_SCHEDULE``): batch 16 x 50, one update every 5 policy steps, prefill 1000, 100
  pretraining updates.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

from md_bench.errors import UserError
from md_bench.nn.optim import OptimConfig

from .base import check_choices, check_learner
from .dreamerv3 import CHOICES as _V3_CHOICES
from .dreamerv3 import DreamerV3, DreamerV3Config

__all__ = ["CHOICES", "PRESETS", "V2_PRESET_NOTES", "V2_SCHEDULE", "DreamerV2", "DreamerV2Config", "apply_v2",
           "v2_optim"]

PRESETS = ("tiny", "small", "dmc", "paper")

#: V2's DMC run schedule (configs.yaml ``dataset: {batch: 16, length: 50}``, ``train_every: 5``, and
#: ``dmc_vision: prefill: 1000, pretrain: 100``). train.py counts ``train_every`` and ``prefill`` in driver
#: steps, i.e. policy steps (the action repeat is inside the env; only the logger multiplies by it), so one
#: update of 16 x 50 every 5 policy steps is a train ratio of 800 / 5 = 160 replayed steps per policy step.
V2_SCHEDULE = ("replay.batch_size=16", "replay.batch_length=50", "run.train_ratio=160", "run.prefill=1000",
               "run.pretrain=100")
_DMC = "DreamerV2's DMC configuration (dmc_vision: MLPs 4 x 400, RSSM deter/hidden 200, CNN depth 48)"
V2_PRESET_NOTES = {"tiny": "CPU smoke sizes", "small": _DMC, "dmc": _DMC, "paper": _DMC}

CHOICES: dict[str, tuple[str, ...]] = {**_V3_CHOICES, "actor_critic.actor.dist": ("normal", "trunc_normal")}

V2_WEIGHT_DECAY = 1e-6  # per step: V2 multiplies every weight by (1 - 1e-6) after each optimiser step


def v2_optim(lr: float) -> OptimConfig:
    """V2's Adam: eps 1e-5, clip 100, decay 1e-6 per step (torch's AdamW decays by lr * weight_decay)."""
    return OptimConfig(lr=lr, eps=1e-5, clip=100.0, weight_decay=V2_WEIGHT_DECAY / lr)


def apply_v2(cfg: DreamerV3Config, name: str) -> None:
    """Set the V2 DMC values (in place) on a config with ``world_model`` and ``actor_critic`` sections."""
    if name not in PRESETS:
        raise UserError(f"unknown preset {name!r}; allowed: {', '.join(PRESETS)}")
    wm, ac = cfg.world_model, cfg.actor_critic
    tiny = name == "tiny"
    units, layers = (64, 1) if tiny else (400, 4)  # V2: every MLP 4 x 400
    depth = 8 if tiny else 48
    size = 64 if tiny else 200
    latents = 8 if tiny else 32
    style = dict(norm="none", act="elu")
    wm.rssm = dataclasses.replace(wm.rssm, deter=size, hidden=size, stoch=latents, classes=latents,
                                  unimix=0.0, initial="zeros", action_clip=0.0, **style)
    wm.encoder = dataclasses.replace(wm.encoder, cnn_depth=depth, cnn_kernels=(4, 4, 4, 4),
                                     cnn_padding="valid", mlp_units=units, mlp_layers=layers,
                                     symlog_inputs=False, **style)
    wm.decoder = dataclasses.replace(wm.decoder, cnn_depth=depth, cnn_kernels=(5, 5, 6, 6),
                                     cnn_padding="valid", cnn_start_channels=32 * depth, mlp_units=units,
                                     mlp_layers=layers,
                                     image_dist="gaussian", vector_dist="mse", outscale=1.0, **style)
    wm.reward = dataclasses.replace(wm.reward, units=units, layers=layers, dist="gaussian", outscale=1.0,
                                    **style)
    wm.cont = dataclasses.replace(wm.cont, units=units, layers=layers, **style)
    wm.use_cont = False  # DMC: pred_discount False, constant discount
    wm.kl = dataclasses.replace(wm.kl, dyn_scale=0.8, rep_scale=0.2, free=1.0, free_mode="mean")
    wm.optim = v2_optim(3e-4)
    ac.actor = dataclasses.replace(ac.actor, units=units, layers=layers, outscale=1.0, dist="trunc_normal",
                                   min_std=0.1, unimix=0.0, entropy=1e-4, grad_cont="backprop",
                                   grad_disc="reinforce", baseline=False, **style)
    ac.critic = dataclasses.replace(ac.critic, units=units, layers=layers, dist="gaussian", outscale=1.0,
                                    **style)
    ac.horizon, ac.discount, ac.lam = 15, 0.99, 0.95
    ac.slow_target, ac.slow_fraction, ac.slow_every, ac.slowreg = True, 1.0, 100, 0.0
    ac.retnorm = "none"
    ac.actor_optim, ac.critic_optim = v2_optim(8e-5), v2_optim(8e-5)


@dataclass
class DreamerV2Config(DreamerV3Config):
    """DreamerV2 agent config: the DreamerV3 fields with V2's values (batch and train ratio: run config)."""

    REFERENCE_PRESET: ClassVar[str] = "dmc"  # V2's one DMC configuration (``dmc_vision``)
    SCHEDULE: ClassVar[tuple[str, ...]] = V2_SCHEDULE
    PRESET_NOTES: ClassVar[dict[str, str]] = V2_PRESET_NOTES

    def validate(self) -> None:
        """Raise UserError for a choice outside its allowed values."""
        check_choices(self, CHOICES)
        check_learner(self.actor_critic, "actor_critic")

    @classmethod
    def preset(cls, name: str) -> DreamerV2Config:
        """``tiny`` (CPU tests), or V2's DMC configuration (``dmc``, ``small``, ``paper``: one DMC size)."""
        cfg = cls()
        apply_v2(cfg, name)
        cfg.validate()
        return cfg


class DreamerV2(DreamerV3):
    """DreamerV2: DreamerV3's composition and update with a :class:`DreamerV2Config`.

    Known difference to danijar/dreamerv2 that is the shared learner's (docs/baselines.md): rewards and
    returns follow the V3 indexing (the reward of t -> t + 1 is predicted at s_{t+1}).
    """

    def __init__(self, cfg: DreamerV2Config, obs_space: Any, act_space: Any, device: Any):
        if not isinstance(cfg, DreamerV2Config):
            raise TypeError(f"DreamerV2 needs a DreamerV2Config, got {type(cfg).__name__}")
        super().__init__(cfg, obs_space, act_space, device)
