"""Tiny world models and replay batches shared by the backbone tests."""

import pytest
import torch

from md_bench.nn.decoders import DecoderConfig
from md_bench.nn.encoders import EncoderConfig
from md_bench.nn.heads import HeadConfig
from md_bench.nn.rssm import RSSMConfig
from md_bench.nn.world_model import WorldModel, WorldModelConfig

B, T = 3, 6


def tiny_config(**kw):
    return WorldModelConfig(
        rssm=RSSMConfig(deter=16, hidden=16, stoch=4, classes=4),
        encoder=EncoderConfig(cnn_depth=4, mlp_units=16, mlp_layers=1),
        decoder=DecoderConfig(cnn_depth=4, mlp_units=16, mlp_layers=1),
        reward=HeadConfig(units=16, layers=1),
        cont=HeadConfig(units=16, layers=1, dist="binary", outscale=1.0), **kw)


def batch(image: bool, discrete: bool, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    obs = (torch.randint(0, 256, (B, T, 64, 64, 3), generator=g, dtype=torch.uint8) if image
           else torch.randn(B, T, 5, generator=g))
    if discrete:
        action = torch.randint(0, 4, (B, T), generator=g)
    else:
        action = torch.rand(B, T, 2, generator=g) * 2 - 1
    is_first = torch.zeros(B, T, dtype=torch.bool)
    is_first[:, 0] = True
    is_terminal = torch.zeros(B, T, dtype=torch.bool)
    is_terminal[0, -1] = True
    return {"obs": obs, "action": action, "reward": torch.randn(B, T, generator=g), "is_first": is_first,
            "is_last": is_terminal.clone(), "is_terminal": is_terminal}


def model(image: bool, discrete: bool, seed: int = 0, **kw):
    torch.manual_seed(seed)
    return WorldModel(tiny_config(**kw), (64, 64, 3) if image else (5,), 4 if discrete else 2, discrete)


@pytest.fixture
def make_batch():
    return batch


@pytest.fixture
def make_model():
    return model


@pytest.fixture(name="tiny_config")
def tiny_config_fixture():
    return tiny_config
