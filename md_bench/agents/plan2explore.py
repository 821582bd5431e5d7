"""Plan2Explore (Sekar et al. 2020) on the V2 backbone (``plan2explore``) and on V3's (``plan2explore_v3``).

``plan2explore`` follows danijar/dreamerv2's ``expl.py``, ``plan2explore_v3`` danijar/dreamerv3's 2023 code.

One world model, an ensemble of one-step predictors (:mod:`md_bench.nn.ensemble`) and two imagination
learners from the same posterior starts: the *exploration* actor-critic maximises the ensemble's
disagreement (the intrinsic reward, which no other learner sees) and the *task* actor-critic maximises the
reward head's prediction. One update: world-model step, ensemble step on the replay posteriors
(inputs and targets detached), task learner, exploration learner.

Which policy acts (docs/baselines.md, "Plan2Explore protocol"): the paper compares Plan2Explore by task
return at the same interaction budget, so by default the exploration policy collects every training
episode (``acting="explore"``) and the task policy, trained in imagination on the learned reward, is the
one evaluated: ``act(..., mode=True)``, the path of the evaluation loop, always uses the task policy.
Switches: ``acting="task"`` or ``"mix"`` (per episode), ``explore_until`` (few-shot: the task policy acts
after that many policy steps) and ``reward_free_until`` (zero-shot: rewards hidden from the agent for that
many updates, so the task policy is learnt only afterwards, from data the exploration policy collected).

The two registered variants differ in backbone and in the explorer's reward (docs/baselines.md):
``plan2explore`` (V2 ``expl_intr_scale: 1.0``, ``expl_extr_scale: 0.0``) explores on the disagreement
alone, summed into one critic; ``plan2explore_v3`` (V3-23 ``expl_rewards: {extr: 1.0, disag: 0.1}``,
``behaviors.py`` ``Explore``) gives the explorer one critic and one return normaliser per reward, the
advantages weighted 1.0 / 1.1 and 0.1 / 1.1 (``explore_critics="separate"``).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

import torch
from torch import nn

from md_bench.errors import UserError
from md_bench.nn.actor_critic import ActorCritic, ActorCriticConfig, Trajectory
from md_bench.nn.ensemble import DISAGREEMENTS, ENSEMBLE_TARGETS, Ensemble, EnsembleConfig
from md_bench.nn.optim import OptimConfig, Optimizer
from md_bench.nn.precision import autocast, resolve_precision
from md_bench.nn.rssm import LatentState
from md_bench.nn.world_model import WorldModel, WorldModelConfig, WorldModelOutput

from .base import check_choices, check_learner, decoded_starts, predicted_reward, zero_latent
from .dreamerv2 import CHOICES as _V2_CHOICES
from .dreamerv2 import V2_PRESET_NOTES, V2_SCHEDULE, DreamerV2Config
from .dreamerv3 import V3_PRESET_NOTES, V3_SCHEDULE, DreamerV3Config

__all__ = ["ACTING", "EXPLORE_CRITICS", "ExplorePolicyState", "Plan2Explore", "Plan2ExploreConfig",
           "Plan2ExploreV3Config"]

ACTING = ("explore", "task", "mix")
EXPLORE_CRITICS = ("summed", "separate")


def _choices() -> dict[str, tuple[str, ...]]:
    choices = {k: v for k, v in _V2_CHOICES.items() if not k.startswith("actor_critic.")}
    for learner in ("task", "explore"):
        choices.update({f"{learner}.{k.removeprefix('actor_critic.')}": v for k, v in _V2_CHOICES.items()
                        if k.startswith("actor_critic.")})
    choices.update({"acting": ACTING, "explore_critics": EXPLORE_CRITICS, "ensemble.target": ENSEMBLE_TARGETS,
                    "ensemble.disagreement": DISAGREEMENTS, "ensemble.norm": ("none", "layer"),
                    "ensemble.act": ("elu", "silu")})
    return choices


@dataclass
class Plan2ExploreConfig:
    """Plan2Explore agent config (danijar/dreamerv2 ``expl_behavior: Plan2Explore`` on its DMC settings)."""

    REFERENCE_PRESET: ClassVar[str] = "dmc"  # DreamerV2's DMC configuration
    SCHEDULE: ClassVar[tuple[str, ...]] = V2_SCHEDULE  # danijar/dreamerv2's DMC run schedule
    PRESET_NOTES: ClassVar[dict[str, str]] = V2_PRESET_NOTES

    world_model: WorldModelConfig = field(default_factory=WorldModelConfig)  # DreamerV2's world model
    task: ActorCriticConfig = field(default_factory=ActorCriticConfig)  # on the reward head (evaluated)
    explore: ActorCriticConfig = field(default_factory=ActorCriticConfig)  # learner on the disagreement
    ensemble: EnsembleConfig = field(default_factory=EnsembleConfig)  # one-step predictors
    intr_scale: float = 1.0  # weight of the disagreement in the exploration reward (V2 ``expl_intr_scale``)
    extr_scale: float = 0.0  # weight of the reward head in the exploration reward (V2 ``expl_extr_scale``)
    explore_critics: str = "summed"  # "summed": one critic on the weighted sum (V2); "separate" (V3-23)
    acting: str = "explore"  # who collects training data: "explore", "task", or "mix" (drawn per episode)
    mix_explore: float = 0.5  # acting="mix": probability that an episode is collected by the explorer
    explore_until: int = 0  # policy steps after which the task policy collects (few-shot); 0: never
    reward_free_until: int = 0  # updates with rewards hidden (no reward loss, no task learner): zero-shot
    precision: str = "auto"  # "auto" (bf16 on CUDA, fp32 on CPU), "fp32", or "bf16" autocast of matmuls/convs

    def validate(self) -> None:
        """Raise UserError for a choice outside its allowed values."""
        check_choices(self, _choices())
        check_learner(self.task, "task")
        check_learner(self.explore, "explore")
        if self.ensemble.members < 2:
            raise UserError("agent.ensemble.members must be at least 2 (disagreement needs two models)")
        if not 0.0 <= self.mix_explore <= 1.0:
            raise UserError("agent.mix_explore must be in [0, 1]")
        if self.explore_until < 0 or self.reward_free_until < 0:
            raise UserError("agent.explore_until and agent.reward_free_until must be >= 0")
        if min(self.intr_scale, self.extr_scale) < 0 or self.intr_scale + self.extr_scale == 0:
            raise UserError("agent.intr_scale and agent.extr_scale must be >= 0, not both 0")

    def curve_policies(self) -> dict[str, str]:
        """Which policy each curve of a run comes from (run.json ``curves``)."""
        collects = {"explore": "sampled exploration policy", "task": "sampled task policy",
                    "mix": f"sampled exploration policy with probability {self.mix_explore:g} per episode, "
                           "else the task policy"}[self.acting]
        if self.explore_until:
            collects += f"; the task policy after {self.explore_until} policy steps"
        return {"eval.csv": "mode of the task policy", "scores.csv": collects}

    def explore_rewards(self) -> dict[str, float]:
        """The exploration learner's reward streams and weights: one summed stream, or one per reward."""
        if self.explore_critics == "summed":
            return {"intr": 1.0}
        return {k: v for k, v in (("extr", self.extr_scale), ("intr", self.intr_scale)) if v}

    @classmethod
    def preset(cls, name: str) -> Plan2ExploreConfig:
        """DreamerV2's preset for the world model and both learners; the V2 ensemble (tiny: 4 x 1 x 64)."""
        v2 = DreamerV2Config.preset(name)
        ensemble = EnsembleConfig()
        if name == "tiny":
            ensemble = dataclasses.replace(ensemble, members=4, units=64, layers=1)
        cfg = cls(world_model=v2.world_model, task=v2.actor_critic, explore=copy.deepcopy(v2.actor_critic),
                  ensemble=ensemble)
        cfg.validate()
        return cfg


@dataclass
class Plan2ExploreV3Config(Plan2ExploreConfig):
    """Plan2Explore of danijar/dreamerv3's 2023 code (``expl_behavior: Explore``) on the V3 backbone.

    World model and task learner are DreamerV3's preset; the explorer is a V3 learner with separate
    ``extr`` (1.0) and ``disag`` (0.1) critics (``expl_rewards``); the ensemble is ``disag_models: 8`` of
    ``disag_head`` (inputs deter, stoch, action; target stoch; LayerNorm + SiLU; 2 x 512 under dmc_vision's
    layers/units overrides, the default 5 x 1024 at ``paper``) trained by ``expl_opt`` (Adam lr 1e-4,
    eps 1e-5, clip 100). The explorer collects (``expl_until: 0``), the task policy is evaluated.
    """

    REFERENCE_PRESET: ClassVar[str] = "dmc"  # DreamerV3's DMC configuration
    SCHEDULE: ClassVar[tuple[str, ...]] = V3_SCHEDULE
    PRESET_NOTES: ClassVar[dict[str, str]] = V3_PRESET_NOTES

    @classmethod
    def preset(cls, name: str) -> Plan2ExploreV3Config:
        """DreamerV3's preset for the world model and both learners, and V3-23's ensemble."""
        v3 = DreamerV3Config.preset(name)
        size = {"tiny": dict(members=4, units=64, layers=1), "paper": dict(units=1024, layers=5)}.get(
            name, dict(units=512, layers=2))
        ensemble = EnsembleConfig(**{"members": 8, **size}, norm="layer", act="silu", target="stoch",
                                  action_cond=True, disagreement="std",
                                  optim=OptimConfig(lr=1e-4, eps=1e-5, clip=100.0))
        cfg = cls(world_model=v3.world_model, task=v3.actor_critic, explore=copy.deepcopy(v3.actor_critic),
                  ensemble=ensemble, intr_scale=0.1, extr_scale=1.0, explore_critics="separate",
                  precision=v3.precision)
        cfg.validate()
        return cfg


class ExplorePolicyState(NamedTuple):
    """The policy carry of N envs: posterior, last action (RSSM format), which policy drives each env."""

    latent: LatentState  # [N] posterior after the last observation
    action: torch.Tensor  # [N, A]
    explore: torch.Tensor  # [N] bool: this episode is collected by the exploration policy (acting="mix")


class Plan2Explore(nn.Module):
    """World model + ensemble + exploration and task actor-critics (docs/architecture.md, "Agents")."""

    def __init__(self, cfg: Plan2ExploreConfig, obs_space: Any, act_space: Any, device: torch.device | str):
        super().__init__()
        cfg.validate()
        self.device = torch.device(device)
        self.cfg = cfg = dataclasses.replace(cfg, precision=resolve_precision(cfg.precision, self.device))
        self.discrete = hasattr(act_space, "n")
        action_dim = int(act_space.n) if self.discrete else int(act_space.shape[0])
        # A private copy of the world-model config: the zero-shot phase switches its reward weight off.
        self.wm = WorldModel(dataclasses.replace(cfg.world_model), tuple(obs_space.shape), action_dim,
                             self.discrete)
        feat = self.wm.feat_dim
        self.ac = ActorCritic(cfg.task, feat, action_dim, self.discrete, precision=cfg.precision)
        self.explore_ac = ActorCritic(cfg.explore, feat, action_dim, self.discrete,
                                      rewards=cfg.explore_rewards(), precision=cfg.precision)
        in_dim = feat + (action_dim if cfg.ensemble.action_cond else 0)
        self.ensemble = Ensemble(in_dim, self._target_dim(), cfg.ensemble)
        self.to(self.device)
        self.wm_opt = Optimizer(self.wm.parameters(), cfg.world_model.optim)
        self.ensemble_opt = Optimizer(self.ensemble.parameters(), cfg.ensemble.optim)  # its parameters only
        self.updates = 0
        self.policy_steps = 0  # env steps (per env) driven by act(mode=False): the few-shot switch

    def _target_dim(self) -> int:
        rssm = self.wm.rssm
        return {"stoch": rssm.cfg.stoch * rssm.cfg.classes, "deter": rssm.deter_dim, "feat": rssm.feat_dim,
                "embed": rssm.embed_dim}[self.cfg.ensemble.target]

    # --- acting -----------------------------------------------------------------------------------------

    def init_policy_state(self, n: int) -> ExplorePolicyState:
        """Zero latent and action for ``n`` envs; the policy choice is drawn at each episode start."""
        rssm = self.wm.rssm
        return ExplorePolicyState(zero_latent(rssm, n, self.device),
                                  torch.zeros(n, rssm.action_dim, device=self.device),
                                  torch.zeros(n, dtype=torch.bool, device=self.device))

    def _explores(self, is_first: torch.Tensor, previous: torch.Tensor) -> torch.Tensor:
        """[N] bool: which envs the exploration policy drives at this (training) step."""
        cfg = self.cfg
        if cfg.explore_until and self.policy_steps >= cfg.explore_until:
            return torch.zeros_like(previous)
        if cfg.acting == "mix":
            drawn = torch.rand(is_first.shape, device=self.device) < cfg.mix_explore
            return torch.where(is_first, drawn, previous)
        return torch.full_like(previous, cfg.acting == "explore")

    @torch.no_grad()
    def act(self, obs: torch.Tensor, is_first: torch.Tensor, state: ExplorePolicyState,
            mode: bool = False) -> tuple[torch.Tensor, ExplorePolicyState]:
        """Posterior step on ``obs`` [N, ...], then an action for each env.

        ``mode=True`` (evaluation) gives the task policy's mode; training steps sample the policy that
        ``acting`` assigns to each env.
        """
        obs, is_first = obs.to(self.device), is_first.to(self.device).bool()
        with autocast(self.device, self.cfg.precision):
            post, _ = self.wm.rssm.obs_step(state.latent, state.action, self.wm.encode(obs), is_first)
            feat = post.feat()
            if mode:
                explore = torch.zeros_like(state.explore)
                action = self.ac.actor.env_action(self.ac.actor(feat).mode)
            else:
                explore = self._explores(is_first, state.explore)
                self.policy_steps += int(is_first.shape[0])
                action = self._sample(feat, explore)
        return action, ExplorePolicyState(post, self.wm.action_input(action), explore)

    def _sample(self, feat: torch.Tensor, explore: torch.Tensor) -> torch.Tensor:
        """Env actions sampled from the exploration policy where ``explore``, the task policy elsewhere."""
        actors = [(self.explore_ac.actor, explore), (self.ac.actor, ~explore)]
        used = [(actor, rows) for actor, rows in actors if bool(rows.any())]
        samples = [(actor.env_action(actor(feat).sample()), rows) for actor, rows in used]
        if len(samples) == 1:
            return samples[0][0]
        (explore_action, _), (task_action, _) = samples
        rows = explore.reshape(-1, *([1] * (explore_action.ndim - 1)))
        return torch.where(rows, explore_action, task_action)

    # --- learning ---------------------------------------------------------------------------------------

    @property
    def reward_free(self) -> bool:
        """Whether this update hides the rewards (the zero-shot protocol's exploration phase)."""
        return self.updates < self.cfg.reward_free_until

    @contextlib.contextmanager
    def _rewards_hidden(self, hidden: bool) -> Iterator[None]:
        """Train the world model without its reward loss while ``hidden`` (reward-free exploration)."""
        cfg = self.wm.cfg
        if hidden:
            self.wm.cfg = dataclasses.replace(cfg, reward_scale=0.0)
        try:
            yield
        finally:
            self.wm.cfg = cfg

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """World model, ensemble, task learner (unless rewards are hidden), exploration learner."""
        reward_free = self.reward_free
        with self._rewards_hidden(reward_free), autocast(self.device, self.cfg.precision):
            out = self.wm.loss(batch)
        metrics = dict(out.metrics)
        metrics["grad_norm/world_model"] = self.wm_opt.step(out.loss)
        metrics.update(self._ensemble_step(batch, out))
        start = out.post.detach().map(lambda x: x.flatten(0, 1))
        start_cont = 1.0 - batch["is_terminal"].float().flatten()
        self._starts = start
        if not reward_free:
            _, task_metrics = self.ac.update(self.wm, start, start_cont, {"extr": self._task_reward})
            metrics.update(task_metrics)
        _, explore_metrics = self.explore_ac.update(self.wm, start, start_cont, self._explore_reward_fns())
        for key, value in explore_metrics.items():
            metrics[f"loss/explore_{key[5:]}" if key.startswith("loss/") else f"explore/{key}"] = value
        metrics["explore/reward_free"] = torch.tensor(float(reward_free), device=self.device)
        self.updates += 1
        return metrics

    def _ensemble_step(self, batch: dict[str, torch.Tensor],
                       out: WorldModelOutput) -> dict[str, torch.Tensor]:
        """Fit the members to (s_t, a_t) -> target(s_{t+1}) on the replay batch, skipping resets."""
        post = out.post.detach()
        target = {"stoch": lambda: post.stoch.flatten(-2), "deter": lambda: post.deter,
                  "feat": post.feat, "embed": lambda: self._embed(batch["obs"])}[self.cfg.ensemble.target]()
        inputs = self._inputs(post.feat()[:, :-1], self.wm.action_input(batch["action"])[:, :-1])
        with autocast(self.device, self.cfg.precision):
            loss = self.ensemble.loss(inputs, target[:, 1:], mask=~batch["is_first"][:, 1:].bool())
        return {"loss/ensemble": loss.detach(), "grad_norm/ensemble": self.ensemble_opt.step(loss)}

    @torch.no_grad()
    def _embed(self, obs: torch.Tensor) -> torch.Tensor:
        with autocast(self.device, self.cfg.precision):
            return self.wm.encode(obs).float()

    def _inputs(self, feat: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Ensemble inputs [h_t, z_t] or [h_t, z_t, a_t] (V2 ``disag_action_cond``)."""
        if not self.cfg.ensemble.action_cond:
            return feat
        return torch.cat([feat, action.to(feat.dtype)], -1)

    def _task_reward(self, traj: Trajectory) -> torch.Tensor:
        """The reward head's prediction at s_1..s_H: the reward of each imagined transition."""
        return predicted_reward(self.wm, traj.feat)

    def _explore_reward_fns(self) -> dict[str, Any]:
        """The exploration learner's reward functions, one per stream of ``explore_rewards()``."""
        if self.cfg.explore_critics == "summed":
            return {"intr": self._explore_reward}
        fns = {"extr": self._hidden_or_task_reward, "intr": self._disagreement}
        return {key: fns[key] for key in self.explore_ac.scales}

    def _disagreement(self, traj: Trajectory) -> torch.Tensor:
        """Disagreement at (s_t, a_t), t < H: the novelty of s_{t+1}, the reward of transition t -> t+1."""
        return self.ensemble.reward(self._inputs(traj.feat[:-1], traj.action[:-1]))

    def _hidden_or_task_reward(self, traj: Trajectory) -> torch.Tensor:
        """The task reward, or zeros while rewards are hidden (zero-shot phase)."""
        reward = self._task_reward(traj)
        return torch.zeros_like(reward) if self.reward_free else reward

    def _explore_reward(self, traj: Trajectory) -> torch.Tensor:
        """``intr_scale`` x disagreement plus ``extr_scale`` x task reward, summed into one stream (V2)."""
        reward = self.cfg.intr_scale * self._disagreement(traj)
        if self.cfg.extr_scale and not self.reward_free:
            reward = reward + self.cfg.extr_scale * self._task_reward(traj)
        return reward

    def imagination_starts(self, n: int) -> dict[str, Any]:
        """Decoded observations of ``n`` of the last update's imagination starts (all replayed)."""
        start = self._starts
        return decoded_starts(self.wm, start, torch.zeros(start.deter.shape[0], dtype=torch.bool), n)

    def get_extra_state(self) -> dict[str, Any]:
        """Optimisers of the world model and the ensemble, and the counters, inside ``state_dict``."""
        return {"updates": self.updates, "policy_steps": self.policy_steps,
                "wm_opt": self.wm_opt.state_dict(), "ensemble_opt": self.ensemble_opt.state_dict()}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`get_extra_state` saved."""
        self.updates, self.policy_steps = state["updates"], state["policy_steps"]
        self.wm_opt.load_state_dict(state["wm_opt"])
        self.ensemble_opt.load_state_dict(state["ensemble_opt"])
