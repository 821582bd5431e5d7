"""A minimal agent for testing the training loop's bookkeeping (not a learner)."""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class ProbeConfig:
    lr: float = 0.1
    nan_at_update: int = -1  # make the loss non-finite at this update (tests the failure path)
    cycle_ratio: float = -1.0  # >= 0: log it as guard/cycle_err_ratio (tests the run summary's guard lines)

    @classmethod
    def preset(cls, name: str) -> ProbeConfig:
        return cls()


class ProbeAgent(nn.Module):
    """Moves one weight towards the mean replayed reward; acts with torch's RNG."""

    def __init__(self, cfg, obs_space, act_space, device):
        super().__init__()
        self.cfg, self.act_space, self.device = cfg, act_space, device
        self.weight = nn.Parameter(torch.zeros(()))
        self.opt = torch.optim.SGD([self.weight], lr=cfg.lr)
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))

    def init_policy_state(self, n):
        return torch.zeros(n)

    def act(self, obs, is_first, state, mode):
        n = obs.shape[0]
        state = torch.where(is_first, torch.zeros_like(state), state + 1)
        low = torch.as_tensor(self.act_space.low)
        high = torch.as_tensor(self.act_space.high)
        action = (low + (high - low) * torch.rand(n, *self.act_space.shape)).to(torch.float32)
        if mode:
            action = torch.zeros_like(action)
        return action, state

    def update(self, batch):
        self.updates += 1
        if int(self.updates) == int(os.environ.get("PROBE_CRASH_AT_UPDATE", "-1")):
            raise SystemExit("simulated crash")  # like a kill: no checkpoint, no status change
        loss = (self.weight - batch["reward"].float().mean()) ** 2
        if int(self.updates) == self.cfg.nan_at_update:
            loss = loss * float("nan")
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        metrics = {"loss/probe": loss.detach(), "probe/weight": self.weight.detach().clone()}
        if self.cfg.cycle_ratio >= 0:
            metrics["guard/cycle_err_ratio"] = torch.tensor(self.cfg.cycle_ratio)
        return metrics

    def state_dict(self, *args, **kwargs):
        return {"module": super().state_dict(), "opt": self.opt.state_dict()}

    def load_state_dict(self, sd, strict=True):
        super().load_state_dict(sd["module"])
        self.opt.load_state_dict(sd["opt"])


#: The loop tests' schedule on Three-Ring (state observations, 500-step episodes, action repeat 1):
#: updates owed after p policy steps = (p - 100) * 64 // (4 * 8) = 2 * (p - 100).
PROBE_SET = ("run.prefill=100", "run.train_ratio=64", "run.eval_every=400", "run.checkpoint_every=500",
             "run.log_every=5", "run.tensorboard=false", "replay.batch_size=4", "replay.batch_length=8",
             "run.eval_episodes=1")


def probe_config(*overrides: str, steps: int = 1200):
    """The probe run's config, exactly as ``md-bench run`` builds it from :func:`probe_argv`."""
    from md_bench.training import resolve_config

    return resolve_config("probe", "tiny", "three_ring", [f"run.steps={steps}", "env.obs=state", *PROBE_SET,
                                                         *overrides])


def probe_argv(out, *overrides: str, steps: int = 1200) -> list[str]:
    """``md-bench run`` arguments of the probe run in ``out``."""
    return ["run", "--algo", "probe", "--env", "three_ring", "--obs", "state", "--steps", str(steps),
            "--out", str(out), "--set", *PROBE_SET, *overrides]
