"""DreamerV3 (Hafner et al. 2023, the "V3-23" code): world model + actor-critic in imagination.

All networks and losses live in :mod:`md_bench.nn`; this file composes them and defines the update step:
world-model learning on the replay batch, then one actor and one critic step on a 15-step imagination
started from every posterior state of the batch (B x T starts).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch
from torch import nn

from md_bench.errors import UserError
from md_bench.nn.actor_critic import ActorCritic, ActorCriticConfig, Trajectory
from md_bench.nn.heads import HEAD_DISTS
from md_bench.nn.optim import Optimizer
from md_bench.nn.precision import PRECISIONS, autocast, resolve_precision
from md_bench.nn.rssm import LatentState
from md_bench.nn.world_model import WorldModel, WorldModelConfig, WorldModelOutput

from .base import PolicyState, check_choices, check_learner, decoded_starts, predicted_reward, zero_latent

__all__ = ["CHOICES", "PRESETS", "V3_PRESET_NOTES", "V3_SCHEDULE", "DreamerV3", "DreamerV3Config"]

PRESETS = ("tiny", "small", "dmc", "paper")

#: V3-23's DMC run schedule (configs.yaml ``batch_size: 16``, ``batch_length: 64``, ``dmc_vision:
#: run.train_ratio: 512``; embodied/run/train.py prefills until ``len(replay) >= batch_steps`` = 1024 and
#: trains at once, no pretraining updates). Applied to every preset but ``tiny`` (training/config.py).
V3_SCHEDULE = ("replay.batch_size=16", "replay.batch_length=64", "run.train_ratio=512", "run.prefill=1024",
               "run.pretrain=0")

_DMC = "DreamerV3's DMC configuration (V3-23 dmc_vision: MLPs 2 x 512, RSSM deter/hidden 512, CNN depth 32)"
#: What each preset is, for the sweep's --dry-run.
V3_PRESET_NOTES = {"tiny": "CPU smoke sizes", "small": _DMC, "dmc": _DMC,
                   "paper": "the MD paper's table (heads 5 x 1024, RSSM hidden 1024, actor/critic 2 x 1024)"}

CHOICES = {
    "precision": PRECISIONS,
    "world_model.kl.free_mode": ("element", "mean"),
    "world_model.rssm.initial": ("learned", "zeros"),
    "world_model.encoder.cnn_padding": ("same", "valid"),
    "world_model.decoder.cnn_padding": ("same", "valid"),
    "world_model.decoder.image_dist": ("mse", "gaussian"),
    "world_model.decoder.vector_dist": ("mse", "symlog_mse", "gaussian"),
    "world_model.reward.dist": HEAD_DISTS,
    "world_model.optim.kind": ("adam", "laprop"),
    "actor_critic.critic.dist": ("symlog_twohot", "symexp_twohot", "mse", "symlog_mse", "gaussian"),
    "actor_critic.actor.grad_cont": ("backprop", "reinforce"),
    "actor_critic.actor.grad_disc": ("backprop", "reinforce"),
    "actor_critic.imag_cont": ("mode", "mean"),
    "actor_critic.retnorm": ("percentile", "none"),
    "actor_critic.actor_optim.kind": ("adam", "laprop"),
    "actor_critic.critic_optim.kind": ("adam", "laprop"),
}


@dataclass
class DreamerV3Config:
    """DreamerV3 agent config; batch size/length and the train ratio belong to the run config."""

    REFERENCE_PRESET: ClassVar[str] = "dmc"  # the published DreamerV3 DMC curves' size (V3-23 dmc_vision)
    SCHEDULE: ClassVar[tuple[str, ...]] = V3_SCHEDULE  # run/replay values of its reference protocol
    PRESET_NOTES: ClassVar[dict[str, str]] = V3_PRESET_NOTES

    world_model: WorldModelConfig = field(default_factory=WorldModelConfig)  # encoder, RSSM, heads, KL, optim
    actor_critic: ActorCriticConfig = field(default_factory=ActorCriticConfig)  # imagination learner
    precision: str = "auto"  # "auto" (bf16 on CUDA, fp32 on CPU), "fp32", or "bf16" autocast of matmuls/convs

    def validate(self) -> None:
        """Raise UserError for a choice outside its allowed values."""
        check_choices(self, CHOICES)
        check_learner(self.actor_critic, "actor_critic")

    @classmethod
    def preset(cls, name: str) -> DreamerV3Config:
        """``tiny`` (CPU tests), ``dmc`` = ``small`` (V3-23 dmc_vision) or ``paper`` (the MD paper's table).

        dmc_vision: 2 x 512 MLPs, RSSM deter and hidden 512, CNN depth 32; paper: 5 x 1024 heads, RSSM hidden
        1024, actor and critic 2 x 1024.
        """
        if name not in PRESETS:
            raise UserError(f"unknown preset {name!r}; allowed: {', '.join(PRESETS)}")
        cfg = cls()
        wm, ac = cfg.world_model, cfg.actor_critic
        if name == "tiny":
            size = dict(units=64, layers=1)
            wm.rssm = dataclasses.replace(wm.rssm, deter=64, hidden=64, stoch=8, classes=8)
            wm.encoder = dataclasses.replace(wm.encoder, cnn_depth=8, mlp_units=64, mlp_layers=1)
            wm.decoder = dataclasses.replace(wm.decoder, cnn_depth=8, mlp_units=64, mlp_layers=1)
        elif name == "paper":
            size = dict(units=1024, layers=5)
            wm.rssm = dataclasses.replace(wm.rssm, hidden=1024)
        else:
            size = dict(units=512, layers=2)
        wm.reward = dataclasses.replace(wm.reward, **size)
        wm.cont = dataclasses.replace(wm.cont, **size)
        actor_size = dict(size, layers=2) if name == "paper" else size  # the paper: actor/critic 2 layers
        ac.actor = dataclasses.replace(ac.actor, **actor_size)
        ac.critic = dataclasses.replace(ac.critic, **actor_size)
        cfg.validate()
        return cfg


class DreamerV3(nn.Module):
    """The DreamerV3 agent of docs/architecture.md ("Agents") for Box or Discrete action spaces."""

    def __init__(self, cfg: DreamerV3Config, obs_space: Any, act_space: Any, device: torch.device | str):
        super().__init__()
        cfg.validate()
        self.device = torch.device(device)
        self.cfg = cfg = dataclasses.replace(cfg, precision=resolve_precision(cfg.precision, self.device))
        self.discrete = hasattr(act_space, "n")
        action_dim = int(act_space.n) if self.discrete else int(act_space.shape[0])
        self.wm = WorldModel(cfg.world_model, tuple(obs_space.shape), action_dim, self.discrete)
        self.ac = ActorCritic(cfg.actor_critic, self.wm.feat_dim, action_dim, self.discrete,
                              precision=cfg.precision)
        self.to(self.device)
        self.wm_opt = Optimizer(self.wm.parameters(), cfg.world_model.optim)
        self.updates = 0

    # --- acting -----------------------------------------------------------------------------------------

    def init_policy_state(self, n: int) -> PolicyState:
        """Zero latent and action for ``n`` envs; ``act`` resets to the initial state where ``is_first``."""
        rssm = self.wm.rssm
        action = torch.zeros(n, rssm.action_dim, device=self.device)
        return PolicyState(zero_latent(rssm, n, self.device), action)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, is_first: torch.Tensor, state: PolicyState,
            mode: bool = False) -> tuple[torch.Tensor, PolicyState]:
        """Posterior step on ``obs`` [N, ...] (uint8 images are normalised as in training), then the actor."""
        obs, is_first = obs.to(self.device), is_first.to(self.device).bool()
        with autocast(self.device, self.cfg.precision):
            embed = self.wm.encode(obs)
            post, _ = self.wm.rssm.obs_step(state.latent, state.action, embed, is_first)
            dist = self.ac.actor(post.feat())
            action = self.ac.actor.env_action(dist.mode if mode else dist.sample())
        return action, PolicyState(post, self.wm.action_input(action))

    # --- learning ---------------------------------------------------------------------------------------

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """World-model step, then actor and critic steps in imagination from all B x T posterior states."""
        out, metrics = self.world_model_step(batch)
        start = out.post.detach().map(lambda x: x.flatten(0, 1))
        start_cont = 1.0 - batch["is_terminal"].float().flatten()
        _, ac_metrics = self.policy_step(start, start_cont, torch.zeros_like(start_cont, dtype=torch.bool))
        metrics.update(ac_metrics)
        self.updates += 1
        return metrics

    def world_model_step(self, batch: dict[str, torch.Tensor],
                         learn: bool = True) -> tuple[WorldModelOutput, dict[str, torch.Tensor]]:
        """The world-model loss on a replay batch and (when ``learn``) one optimiser step on it."""
        with autocast(self.device, self.cfg.precision), torch.set_grad_enabled(learn):
            out = self.wm.loss(batch)
        metrics = dict(out.metrics)
        if learn:
            metrics["grad_norm/world_model"] = self.wm_opt.step(out.loss)
        return out, metrics

    def policy_step(self, start: LatentState, start_cont: torch.Tensor,
                    generated: torch.Tensor) -> tuple[Trajectory, dict[str, torch.Tensor]]:
        """An actor and a critic step imagining from ``start`` [N]; ``generated`` marks generated starts."""
        self._starts, self._generated = start, generated
        return self.ac.update(self.wm, start, start_cont, {"extr": self._task_reward})

    def imagination_starts(self, n: int) -> dict[str, Any]:
        """Decoded observations of ``n`` of the last update's imagination starts and which were generated."""
        return decoded_starts(self.wm, self._starts, self._generated, n)

    def _task_reward(self, traj: Trajectory) -> torch.Tensor:
        """The reward head's prediction at s_1..s_H: the reward of each imagined transition."""
        return predicted_reward(self.wm, traj.feat)

    def get_extra_state(self) -> dict[str, Any]:
        """The world-model optimiser and the update counter travel inside ``state_dict``."""
        return {"updates": self.updates, "wm_opt": self.wm_opt.state_dict()}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`get_extra_state` saved."""
        self.updates = state["updates"]
        self.wm_opt.load_state_dict(state["wm_opt"])
