"""The shared backbone: maths, layers, RSSM, world model and the imagination learner, each written once.

See docs/backbone.md for the module map and what each agent reuses.
"""

from md_bench.nn.actor_critic import Actor, ActorConfig, ActorCritic, ActorCriticConfig, Trajectory
from md_bench.nn.distributions import (
    MSE,
    Bernoulli,
    Distribution,
    Gaussian,
    OneHotCategorical,
    SymlogMSE,
    TwoHot,
    twohot_encode,
)
from md_bench.nn.heads import Head, HeadConfig
from md_bench.nn.normalizers import PercentileNormalizer
from md_bench.nn.optim import OptimConfig, Optimizer
from md_bench.nn.returns import lambda_return
from md_bench.nn.rssm import RSSM, KLConfig, LatentState, RSSMConfig, kl_loss
from md_bench.nn.transforms import symexp, symlog
from md_bench.nn.world_model import WorldModel, WorldModelConfig, WorldModelOutput

__all__ = [
    "MSE",
    "RSSM",
    "Actor",
    "ActorConfig",
    "ActorCritic",
    "ActorCriticConfig",
    "Bernoulli",
    "Distribution",
    "Gaussian",
    "Head",
    "HeadConfig",
    "KLConfig",
    "LatentState",
    "OneHotCategorical",
    "OptimConfig",
    "Optimizer",
    "PercentileNormalizer",
    "RSSMConfig",
    "SymlogMSE",
    "Trajectory",
    "TwoHot",
    "WorldModel",
    "WorldModelConfig",
    "WorldModelOutput",
    "kl_loss",
    "lambda_return",
    "symexp",
    "symlog",
    "twohot_encode",
]
