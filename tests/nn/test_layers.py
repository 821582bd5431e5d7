import math

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from md_bench.nn.decoders import CNNDecoder, DecoderConfig, MLPDecoder
from md_bench.nn.encoders import CNNEncoder, EncoderConfig, MLPEncoder
from md_bench.nn.layers import MLP, ChannelLayerNorm, Dense, LayerNorm, init_, output_linear
from md_bench.nn.precision import autocast, to_compute_dtype
from md_bench.nn.transforms import symlog


def test_dense_has_no_bias_before_a_norm_and_eps_1e_3():
    block = Dense(8, 16)
    assert block[0].bias is None and isinstance(block[1], LayerNorm) and block[1].eps == 1e-3
    assert isinstance(block[2], nn.SiLU)
    v2 = Dense(8, 16, norm="none", act="elu")
    assert v2[0].bias is not None and isinstance(v2[1], nn.Identity) and isinstance(v2[2], nn.ELU)
    with pytest.raises(ValueError, match="allowed"):
        Dense(8, 16, act="gelu2")


def test_mlp_depth_and_width():
    mlp = MLP(10, 32, 3)
    assert len(mlp) == 3 and mlp.out_dim == 32
    assert mlp(torch.randn(4, 10)).shape == (4, 32)
    assert MLP(10, 32, 0).out_dim == 10


def test_init_scales():
    torch.manual_seed(0)
    layer = init_(nn.Linear(600, 400)).requires_grad_(False)  # fan avg 500: std sqrt(1/500), cut at 2 std
    std = math.sqrt(1 / 500)
    assert abs(float(layer.weight.std()) - std) < 0.02 * std
    assert float(layer.weight.abs().max()) <= 2 * std / 0.87962566103423978 + 1e-6
    assert float(layer.bias.abs().max()) == 0.0
    uniform = init_(nn.Linear(600, 400), dist="uniform", scale=2.0).requires_grad_(False)
    assert float(uniform.weight.abs().max()) <= math.sqrt(3 * 2.0 / 500)
    assert abs(float(uniform.weight.std()) - math.sqrt(2.0 / 500)) < 0.02 * math.sqrt(2.0 / 500)
    assert float(output_linear(8, 255, outscale=0.0).weight.detach().abs().max()) == 0.0
    conv = init_(nn.Conv2d(16, 32, 4)).requires_grad_(False)  # fans 16*16 and 32*16: avg 384
    assert abs(float(conv.weight.std()) - math.sqrt(1 / 384)) < 0.05 * math.sqrt(1 / 384)


def test_layer_norm_uses_fp32_statistics_under_bf16_autocast():
    torch.manual_seed(0)
    norm = LayerNorm(64)
    x = torch.randn(4, 64) * 100 + 1000  # bf16 statistics would lose the small spread around 1000
    reference = F.layer_norm(x.bfloat16().float(), (64,), eps=1e-3)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = norm(x.bfloat16())
        out32 = LayerNorm(64, fp32_output=True)(x.bfloat16())
    assert out.dtype == torch.bfloat16 and out32.dtype == torch.float32
    torch.testing.assert_close(out.float(), reference, atol=0.02, rtol=0.01)  # only the output is rounded
    torch.testing.assert_close(out32, reference)
    torch.testing.assert_close(norm(x), F.layer_norm(x, (64,), eps=1e-3))


def test_channel_layer_norm_normalises_each_pixel_over_channels():
    x = torch.randn(2, 5, 3, 4).to(memory_format=torch.channels_last)
    out = ChannelLayerNorm(5)(x)
    expected = F.layer_norm(x.permute(0, 2, 3, 1), (5,), eps=1e-3).permute(0, 3, 1, 2)
    torch.testing.assert_close(out, expected)


def test_cnn_encoder_and_decoder_shapes():
    cfg = EncoderConfig(cnn_depth=4)
    enc = CNNEncoder((64, 64, 3), cfg)
    assert enc.out_shape == (32, 4, 4) and enc.out_dim == 512  # 4 stride-2 convs: 64 -> 4, depth 4 -> 32
    assert enc(torch.randn(2, 3, 64, 64, 3)).shape == (2, 3, 512)
    dec = CNNDecoder(20, (64, 64, 3), DecoderConfig(cnn_depth=4))
    assert dec.minres == 4 and dec.start_ch == 32
    assert dec(torch.randn(2, 3, 20)).shape == (2, 3, 64, 64, 3)


def test_v2_valid_convs():
    enc = CNNEncoder((64, 64, 3), EncoderConfig(cnn_depth=48, cnn_padding="valid", norm="none", act="elu"))
    assert enc.out_dim == 1536  # DreamerV2's embedding: 2 x 2 x 384
    v2_dec = DecoderConfig(cnn_depth=4, cnn_kernels=(5, 5, 6, 6), cnn_padding="valid")
    dec = CNNDecoder(20, (64, 64, 3), v2_dec)
    assert dec(torch.randn(2, 20)).shape == (2, 64, 64, 3)
    with pytest.raises(ValueError, match="not the image shape"):
        CNNDecoder(20, (64, 64, 3), DecoderConfig(cnn_depth=4, cnn_padding="valid"))


def test_mlp_encoder_symlogs_inputs_and_decoder_shape():
    torch.manual_seed(0)
    enc = MLPEncoder(3, EncoderConfig(mlp_units=16, mlp_layers=2))
    x = torch.tensor([[100.0, -5.0, 0.5]])
    torch.testing.assert_close(enc(x), enc.net(symlog(x)))
    assert MLPDecoder(7, 3, DecoderConfig(mlp_units=16, mlp_layers=2))(torch.randn(4, 7)).shape == (4, 3)


def test_precision_switch():
    x = torch.randn(3)
    assert to_compute_dtype(x) is x
    with autocast(torch.device("cpu"), "bf16"):
        assert to_compute_dtype(x).dtype == torch.bfloat16
        assert nn.Linear(3, 2)(x).dtype == torch.bfloat16
    with autocast(torch.device("cpu"), "fp32"):
        assert nn.Linear(3, 2)(x).dtype == torch.float32
    with pytest.raises(ValueError, match="allowed: fp32, bf16"):
        autocast(torch.device("cpu"), "fp16")
