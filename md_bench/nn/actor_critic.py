"""Actor-critic learning in imagination, reusable by every agent (DreamerV3 Sec. 2, Eq. 6-11).

:class:`ActorCritic` owns an actor, one critic (plus its slow EMA copy and return normaliser) per reward
stream, and their optimisers. :meth:`ActorCritic.update` imagines from start states [N] that the caller
supplies (posterior states of a replay batch, generated states, ...) and rewards that the caller defines,
so Plan2Explore can run two learners on different rewards and Mind Dreamer one on generated starts.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

import torch
from torch import nn

from md_bench.nn.distributions import Distribution, Gaussian, OneHotCategorical, TruncatedNormal
from md_bench.nn.heads import Head, HeadConfig
from md_bench.nn.layers import MLP, output_linear
from md_bench.nn.normalizers import PercentileNormalizer
from md_bench.nn.optim import OptimConfig, Optimizer
from md_bench.nn.precision import autocast, to_compute_dtype
from md_bench.nn.returns import lambda_return
from md_bench.nn.rssm import LatentState, Policy

__all__ = [
    "Actor", "ActorConfig", "ActorCritic", "ActorCriticConfig", "ImagineModel", "RewardFn", "Trajectory",
    "critic_terms", "ema_",
]


class Trajectory(NamedTuple):
    """An imagined rollout; time along dim 0 (H + 1 states), N rollouts."""

    state: LatentState  # [H + 1, N]; state[0] is the start
    feat: torch.Tensor  # [H + 1, N, F] state.feat() in the compute dtype (backprop: carries the gradient)
    action: torch.Tensor  # [H + 1, N, A] a_t taken at state t (RSSM input format)
    cont: torch.Tensor  # [H + 1, N] continue flags; cont[0] comes from the data (1 - is_terminal)
    weight: torch.Tensor  # [H + 1, N] loss weights cumprod(discount * cont) / discount


# A reward stream: [H, N], the reward of transition t -> t + 1 (predicted at s_{t+1}).
RewardFn = Callable[[Trajectory], torch.Tensor]


class ImagineModel(Protocol):
    """What the learner needs from a world model."""

    def imagine(self, start: LatentState, policy: Policy, horizon: int) -> tuple[LatentState, torch.Tensor]:
        """States [H + 1, N] and actions [H + 1, N, A]."""

    def continuation(self, feat: torch.Tensor, mode: bool = True) -> torch.Tensor:
        """Continue flags [...] of features [..., F]."""


@dataclass
class ActorConfig:
    """The policy network and its loss."""

    units: int = 512  # width of the hidden layers
    layers: int = 2  # number of hidden layers
    norm: str = "layer"  # "layer" (V3) or "none" (V2)
    act: str = "silu"  # "silu" (V3) or "elu" (V2)
    outscale: float = 1.0  # init scale of the output layer
    dist: str = "normal"  # Box actions: "normal" Normal(tanh mu, sigma) (V3); "trunc_normal" on [-1, 1] (V2)
    min_std: float = 0.1  # normal: sigma = (max_std - min_std) sigmoid(raw + 2) + min_std; trunc_normal:
    # sigma = 2 sigmoid(raw / 2) + min_std (V2's "sigmoid2", max_std unused)
    max_std: float = 1.0  # upper end of sigma (normal)
    unimix: float = 0.01  # uniform mixture of the discrete actor (V3: 1%)
    entropy: float = 3e-4  # entropy bonus eta (V3 Eq. 11)
    grad_cont: str = "backprop"  # Box actions: "backprop" through the dynamics (V3-23) or "reinforce" (V3-24)
    grad_disc: str = "reinforce"  # discrete actions: "reinforce" (straight-through "backprop" also works)
    baseline: bool = True  # backprop objective: return - v(s_t) (V3-23 code) or, False, -return only (V2)


def _ac_optim() -> OptimConfig:
    return OptimConfig(lr=3e-5, eps=1e-5, clip=100.0)


@dataclass
class ActorCriticConfig:
    """Imagination, returns, actor, critic and their optimisers (V3-23 defaults, the paper's table)."""

    actor: ActorConfig = field(default_factory=ActorConfig)  # policy network and loss
    critic: HeadConfig = field(default_factory=HeadConfig)  # critic network: two-hot, zero-initialised output
    horizon: int = 15  # imagination steps H (H + 1 states)
    discount: float = 0.997  # gamma (the paper's table; V3-23 uses 1 - 1/333)
    lam: float = 0.95  # lambda of the lambda-returns
    imag_cont: str = "mode"  # imagined continue flags: the head's "mode" (V3-23) or "mean" probability
    slow_fraction: float = 0.02  # EMA rate of the slow critic
    slow_every: int = 1  # updates between slow-critic EMA steps (V2: fraction 1.0 every 100)
    slow_target: bool = False  # bootstrap the returns from the slow critic (V2) instead of the online one
    slowreg: float = 1.0  # weight of the critic's regulariser towards the slow critic's prediction
    retnorm: str = "percentile"  # "percentile": divide advantages by max(1, P95 - P5) (V3); "none" (V2)
    retnorm_decay: float = 0.99  # EMA decay of the percentiles
    retnorm_low: float = 5.0  # lower percentile
    retnorm_high: float = 95.0  # upper percentile
    retnorm_limit: float = 1.0  # the scale is max(limit, high - low)
    actor_optim: OptimConfig = field(default_factory=lambda: _ac_optim())  # actor optimiser
    critic_optim: OptimConfig = field(default_factory=lambda: _ac_optim())  # critic optimiser


class Actor(nn.Module):
    """Features -> action distribution: Normal(tanh mu, sigma) for Box spaces, unimix one-hot for Discrete.

    ``ActorConfig.dist="trunc_normal"`` gives DreamerV2's TruncNormal(tanh mu, sigma) on [-1, 1] instead.
    """

    def __init__(self, feat_dim: int, action_dim: int, discrete: bool, cfg: ActorConfig):
        super().__init__()
        self.cfg, self.action_dim, self.discrete = cfg, action_dim, discrete
        self.net = MLP(feat_dim, cfg.units, cfg.layers, cfg.norm, cfg.act)
        self.out = output_linear(self.net.out_dim, action_dim if discrete else 2 * action_dim, cfg.outscale)

    def raw(self, feat: torch.Tensor) -> torch.Tensor:
        """Output-layer values; :meth:`dist` turns them into the distribution."""
        return self.out(self.net(feat))

    def dist(self, raw: torch.Tensor) -> Distribution:
        """pi(a | s) from :meth:`raw` outputs."""
        if self.discrete:
            return OneHotCategorical(raw, unimix=self.cfg.unimix)
        mean, std = raw.float().chunk(2, -1)
        if self.cfg.dist == "trunc_normal":  # V2 (Hafner et al. 2021), DMC actor
            std = 2.0 * torch.sigmoid(std / 2.0) + self.cfg.min_std
            return TruncatedNormal(torch.tanh(mean), std, -1.0, 1.0, event_ndims=1)
        std = (self.cfg.max_std - self.cfg.min_std) * torch.sigmoid(std + 2.0) + self.cfg.min_std
        return Gaussian(torch.tanh(mean), std, event_ndims=1)

    def forward(self, feat: torch.Tensor) -> Distribution:
        """pi(a | s) for features [..., F]."""
        return self.dist(self.raw(feat))

    def env_action(self, action: torch.Tensor) -> torch.Tensor:
        """Env format: int64 index for Discrete, float clipped to [-1, 1] for Box."""
        if self.discrete:
            return action.argmax(-1)
        return action.float().clamp(-1.0, 1.0)


class ActorCritic(nn.Module):
    """Actor, a critic per reward stream (weighted by ``rewards``), slow critics, normalisers, optimisers."""

    def __init__(self, cfg: ActorCriticConfig, feat_dim: int, action_dim: int, discrete: bool,
                 rewards: Mapping[str, float] | None = None, precision: str = "fp32"):
        super().__init__()
        self.cfg, self.precision = cfg, precision
        self.scales = dict(rewards or {"extr": 1.0})
        self.actor = Actor(feat_dim, action_dim, discrete, cfg.actor)
        self.critics = nn.ModuleDict({k: Head(feat_dim, cfg.critic) for k in self.scales})
        self.slow_critics = nn.ModuleDict({k: copy.deepcopy(c).requires_grad_(False)
                                           for k, c in self.critics.items()})
        self.normalizers = nn.ModuleDict({k: PercentileNormalizer(cfg.retnorm_decay, cfg.retnorm_low,
                                                                  cfg.retnorm_high, cfg.retnorm_limit)
                                          for k in self.scales})
        self.actor_opt = Optimizer(self.actor.parameters(), cfg.actor_optim)
        self.critic_opt = Optimizer(self.critics.parameters(), cfg.critic_optim)
        self.grad = cfg.actor.grad_disc if discrete else cfg.actor.grad_cont
        self.updates = 0

    def update(self, model: ImagineModel, start: LatentState, start_cont: torch.Tensor,
               reward_fns: Mapping[str, RewardFn]) -> tuple[Trajectory, dict[str, torch.Tensor]]:
        """One actor step and one critic step on a fresh imagination from ``start`` [N].

        ``start_cont`` [N] is 1 - is_terminal of the start states; ``reward_fns`` maps each reward stream
        of the constructor to its reward function. Returns the trajectory (detached) and 0-dim metrics.
        """
        cfg = self.cfg
        assert set(reward_fns) == set(self.scales), f"rewards {sorted(reward_fns)} != {sorted(self.scales)}"
        backprop = self.grad == "backprop"
        device = start.deter.device
        with autocast(device, self.precision):
            traj, policy = self._imagine(model, start.detach(), start_cont, backprop)
            weight = traj.weight[:-1]
            advantage: torch.Tensor | float = 0.0
            critic_loss: torch.Tensor | float = 0.0
            metrics: dict[str, torch.Tensor] = {}
            total = sum(self.scales.values())
            baseline = not backprop or cfg.actor.baseline  # REINFORCE always subtracts v(s_t)
            for key, reward_fn in reward_fns.items():
                adv, loss, mets = self._critic_terms(key, traj, reward_fn(traj), weight, baseline)
                advantage = advantage + adv * (self.scales[key] / total)
                critic_loss = critic_loss + loss
                suffix = "" if len(self.scales) == 1 else f"_{key}"
                metrics.update({f"{name}{suffix}": v for name, v in mets.items()})
            if backprop:  # V3 Eq. 11, dynamics backpropagation: maximise the normalised return directly
                actor_term = -advantage  # V2 (baseline=False): -(lambda-return), V2 agent.py actor_loss
            else:  # REINFORCE with the normalised advantage as a constant
                actor_term = -policy.log_prob(traj.action.detach())[:-1] * advantage.detach()
            entropy = policy.entropy()[:-1]
            actor_loss = ((actor_term - cfg.actor.entropy * entropy) * weight).mean()
        metrics["grad_norm/actor"] = self.actor_opt.step(actor_loss, retain_graph=backprop)
        metrics["grad_norm/critic"] = self.critic_opt.step(critic_loss)
        self.updates += 1
        if self.updates % cfg.slow_every == 0:
            self._update_slow()
        metrics.update({"loss/actor": actor_loss.detach(), "loss/critic": critic_loss.detach(),
                        "actor/entropy": entropy.detach().mean()})
        if not self.actor.discrete:
            metrics["actor/std"] = policy.std.detach().mean()
        traj = traj._replace(state=traj.state.detach(), feat=traj.feat.detach(), action=traj.action.detach())
        return traj, metrics

    def _imagine(self, model: ImagineModel, start: LatentState, start_cont: torch.Tensor,
                 backprop: bool) -> tuple[Trajectory, Distribution]:
        """Roll out the actor (on stop-gradient features); the trajectory and its policy distribution.

        In backprop mode the rollout keeps the graph and the per-step actor outputs are reused for the
        entropy; in REINFORCE mode the rollout runs without a graph and the actor is applied once to all
        states, which is the same function of the same inputs.
        """
        raws: list[torch.Tensor] = []

        def policy(state: LatentState) -> torch.Tensor:
            raw = self.actor.raw(state.feat().detach())
            raws.append(raw)
            return self.actor.dist(raw).sample()

        with torch.set_grad_enabled(backprop and torch.is_grad_enabled()):
            states, actions = model.imagine(start, policy, self.cfg.horizon)
        feat = to_compute_dtype(states.feat())  # one cast for the critic, reward, continue and actor heads
        with torch.no_grad():
            cont = model.continuation(feat[1:].detach(), mode=self.cfg.imag_cont == "mode").float()
            cont = torch.cat([start_cont.float()[None], cont], 0)
            weight = torch.cumprod(self.cfg.discount * cont, 0) / self.cfg.discount
        dist = self.actor.dist(torch.stack(raws)) if backprop else self.actor(feat.detach())
        return Trajectory(states, feat, actions, cont, weight), dist

    def _critic_terms(self, key: str, traj: Trajectory, reward: torch.Tensor, weight: torch.Tensor,
                      baseline: bool) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """(advantage [H, N] normalised, critic loss, metrics) of one reward stream (V3 Eq. 7-10)."""
        norm = self.normalizers[key] if self.cfg.retnorm == "percentile" else None
        return critic_terms(self.critics[key], self.slow_critics[key], norm, traj, reward, weight,
                            self.cfg.discount, self.cfg, baseline=baseline)

    def _update_slow(self) -> None:
        for key, critic in self.critics.items():
            ema_(self.slow_critics[key], critic, self.cfg.slow_fraction)

    def get_extra_state(self) -> dict[str, Any]:
        """Optimisers and the update counter travel inside the module's state_dict."""
        return {"updates": self.updates, "actor_opt": self.actor_opt.state_dict(),
                "critic_opt": self.critic_opt.state_dict()}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`get_extra_state` saved."""
        self.updates = state["updates"]
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])


def critic_terms(critic: Head, slow: Head, normalizer: PercentileNormalizer | None, traj: Trajectory,
                 reward: torch.Tensor, weight: torch.Tensor, discount: float,
                 cfg: ActorCriticConfig,
                 baseline: bool = True) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
    """(advantage [H, N], critic loss, metrics) of a critic learned by lambda-returns (V3 Eq. 7-10).

    ``discount`` is the critic's own: gamma for values, gamma^2 for Mind Dreamer's uncertainty function U.
    The advantage is divided by the normaliser's scale (``None``: no normalisation, V2). ``cfg`` gives the
    lambda, the bootstrap source (online or slow critic) and the slow-critic regulariser weight. Without
    ``baseline`` the "advantage" is the normalised return itself (V2's dynamics-backprop objective).
    """
    horizon = reward.shape[0]
    assert reward.shape == traj.cont[1:].shape, f"reward {reward.shape} != [H, N] {traj.cont[1:].shape}"
    logits = critic.raw(traj.feat)  # one pass serves the bootstrap and the critic loss
    value = critic.dist(logits).pred()
    boot = slow(traj.feat).pred() if cfg.slow_target else value
    ret = lambda_return(reward.float(), boot, traj.cont[1:], discount, cfg.lam)
    scale = normalizer(ret)[1] if normalizer is not None else torch.ones((), device=ret.device)
    adv = ((ret - boot[:horizon]) if baseline else ret) / scale
    dist = critic.dist(logits[:horizon])
    with torch.no_grad():
        slow_pred = slow(traj.feat[:horizon].detach()).pred()
    loss = dist.loss(ret.detach()) + cfg.slowreg * dist.loss(slow_pred)
    loss = (loss * weight).mean()
    metrics = {"return/scale": scale.detach(), "return/mean": ret.detach().mean(),
               "value/mean": value.detach().mean(), "reward/imagined": reward.detach().float().mean()}
    return adv, loss, metrics


@torch.no_grad()
def ema_(slow: nn.Module, online: nn.Module, fraction: float) -> None:
    """Move ``slow`` towards ``online``: slow += fraction * (online - slow); fraction 1 is a hard copy."""
    for slow_p, p in zip(slow.parameters(), online.parameters(), strict=True):
        slow_p.lerp_(p, fraction)
