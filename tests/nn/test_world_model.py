import dataclasses

import pytest
import torch

from md_bench.nn.world_model import WorldModel

B, T = 3, 6


@pytest.mark.parametrize("image,discrete", [(True, False), (False, True)])
def test_loss_outputs(image, discrete, make_model, make_batch):
    wm = make_model(image, discrete)
    out = wm.loss(make_batch(image, discrete))
    assert out.loss.ndim == 0 and torch.isfinite(out.loss)
    assert out.post.deter.shape == (B, T, 16) and out.kl.shape == (B, T) and not out.kl.requires_grad
    key = "loss/image" if image else "loss/vector"
    for name in (key, "loss/reward", "loss/cont", "kl/dyn", "kl/rep", "loss/world_model"):
        assert out.metrics[name].ndim == 0 and not out.metrics[name].requires_grad
    expected = (out.metrics[key] + out.metrics["loss/reward"] + out.metrics["loss/cont"]
                + 0.5 * out.metrics["kl/dyn"] + 0.1 * out.metrics["kl/rep"])
    torch.testing.assert_close(out.loss.detach(), expected)


def test_image_preprocessing_and_mse_summed_over_pixels(make_model):
    wm = make_model(True, False)
    pixels = torch.tensor([0, 255], dtype=torch.uint8)
    torch.testing.assert_close(wm.preprocess(pixels), torch.tensor([-0.5, 0.5]))
    floats = torch.tensor([0.0, 51.0, 255.0])  # a float image is scaled into a new tensor, never in place
    assert torch.equal(wm.preprocess(floats), floats / 255.0 - 0.5)
    assert torch.equal(floats, torch.tensor([0.0, 51.0, 255.0]))
    state = wm.rssm.initial(2)
    dist = wm.decode(state)
    target = dist.pred() + 0.1
    torch.testing.assert_close(dist.loss(target), torch.full((2,), 64 * 64 * 3 * 0.01), rtol=1e-4, atol=0)


def test_reward_head_starts_at_exactly_zero(make_model):
    wm = make_model(True, False)
    assert float(wm.reward(torch.randn(10, wm.feat_dim)).pred().detach().abs().max()) == 0.0


def test_last_action_of_the_chunk_is_never_fed(make_model, make_batch):
    wm, data = make_model(False, False), make_batch(False, False)
    torch.manual_seed(1)
    a = wm.loss(data)
    data["action"][:, -1] = 1.0
    torch.manual_seed(1)
    b = wm.loss(data)
    torch.testing.assert_close(a.loss, b.loss)
    data["action"][:, 2] = -1.0  # a_2 feeds the step that observes o_3
    torch.manual_seed(1)
    c = wm.loss(data)
    torch.testing.assert_close(a.post.deter[:, :3], c.post.deter[:, :3])
    assert not torch.allclose(a.post.deter[:, 3], c.post.deter[:, 3])


def test_is_first_mid_chunk_forgets_the_past(make_model, make_batch):
    wm, data = make_model(False, True), make_batch(False, True)
    data["is_first"][:, 3] = True
    torch.manual_seed(2)
    a = wm.loss(data)
    data["obs"][:, :3] += 5.0
    data["action"][:, :3] = (data["action"][:, :3] + 1) % 4
    torch.manual_seed(2)
    b = wm.loss(data)
    torch.testing.assert_close(a.post.deter[:, 3:], b.post.deter[:, 3:])
    torch.testing.assert_close(a.post.logits[:, 3:], b.post.logits[:, 3:])


def test_continue_target_is_one_minus_terminal_and_the_head_can_be_switched_off(make_model, make_batch):
    wm, data = make_model(False, False), make_batch(False, False)
    out = wm.loss(data)
    logits = wm.cont.raw(out.post.feat()).squeeze(-1)
    target = torch.ones(B, T)
    target[0, -1] = 0.0  # the one terminal step
    manual = torch.nn.functional.binary_cross_entropy_with_logits(logits, target)
    torch.testing.assert_close(out.metrics["loss/cont"], manual.detach())
    no_cont = make_model(False, False, use_cont=False)
    assert no_cont.cont is None and "loss/cont" not in no_cont.loss(data).metrics
    torch.testing.assert_close(no_cont.continuation(torch.zeros(4, no_cont.feat_dim)), torch.ones(4))


def test_decoder_and_kl_switches_for_v2(make_batch, tiny_config):
    cfg = tiny_config()
    cfg = dataclasses.replace(cfg, decoder=dataclasses.replace(cfg.decoder, vector_dist="gaussian"))
    torch.manual_seed(0)
    wm = WorldModel(cfg, (5,), 2, False)
    assert torch.isfinite(wm.loss(make_batch(False, False)).loss)
