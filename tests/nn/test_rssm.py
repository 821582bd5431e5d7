import pytest
import torch

from md_bench.nn.distributions import OneHotCategorical
from md_bench.nn.rssm import RSSM, KLConfig, LatentState, RSSMConfig, kl_loss

CFG = RSSMConfig(deter=16, hidden=16, stoch=4, classes=5)


def make(seed=0, **kw):
    torch.manual_seed(seed)
    return RSSM(RSSMConfig(**{**CFG.__dict__, **kw}), action_dim=3, embed_dim=7)


def test_learned_initial_state():
    rssm = make()
    with torch.no_grad():
        rssm.initial_deter.fill_(0.5)
    init = rssm.initial(2)
    torch.testing.assert_close(init.deter, torch.full((2, 16), torch.tanh(torch.tensor(0.5)).item()))
    assert torch.equal(init.stoch.argmax(-1), init.logits.argmax(-1))  # z0 is the prior's mode
    assert init.feat().shape == (2, 16 + 20)


def test_obs_step_resets_where_is_first():
    rssm = make()
    embed, action = torch.randn(3, 7), torch.randn(3, 3)
    noise = rssm.initial(3).map(lambda x: x + torch.randn_like(x))
    torch.manual_seed(1)
    post_a, _ = rssm.obs_step(noise, action, embed, torch.tensor([True, True, False]))
    torch.manual_seed(1)
    post_b, _ = rssm.obs_step(rssm.initial(3), torch.zeros(3, 3), embed, torch.tensor([True, True, True]))
    torch.testing.assert_close(post_a.deter[:2], post_b.deter[:2])  # the carried state and action are ignored
    assert not torch.allclose(post_a.deter[2], post_b.deter[2])


def test_observe_equals_a_loop_of_obs_steps(monkeypatch):
    # observe draws all priors after the loop: compare with deterministic "samples".
    monkeypatch.setattr(OneHotCategorical, "sample", lambda self: self.mode)
    rssm = make()
    batch, length = 2, 5
    embed, prev_action = torch.randn(batch, length, 7), torch.randn(batch, length, 3)
    is_first = torch.zeros(batch, length, dtype=torch.bool)
    is_first[:, 0] = True
    is_first[1, 3] = True
    torch.manual_seed(3)
    post, prior = rssm.observe(embed, prev_action, is_first)
    torch.manual_seed(3)
    state = rssm.initial(batch)
    for t in range(length):
        state, step_prior = rssm.obs_step(state, prev_action[:, t], embed[:, t], is_first[:, t])
        torch.testing.assert_close(post.deter[:, t], state.deter)
        torch.testing.assert_close(post.logits[:, t], state.logits)
        torch.testing.assert_close(prior.logits[:, t], step_prior.logits)
    assert post.deter.shape == (batch, length, 16) and post.stoch.shape == (batch, length, 4, 5)


def test_actions_are_clipped_to_unit_magnitude():
    rssm = make()
    start = rssm.initial(2)
    torch.manual_seed(5)
    big = rssm.img_step(start, torch.tensor([[3.0, -7.0, 0.5], [1.5, 0.2, -0.2]]))
    torch.manual_seed(5)
    clipped = rssm.img_step(start, torch.tensor([[1.0, -1.0, 0.5], [1.0, 0.2, -0.2]]))
    torch.testing.assert_close(big.deter, clipped.deter)


def test_imagine_shapes_and_start():
    rssm = make()
    start = rssm.initial(6)
    states, actions = rssm.imagine(start, lambda s: torch.tanh(s.deter[..., :3]), horizon=4)
    assert states.deter.shape == (5, 6, 16) and actions.shape == (5, 6, 3)
    torch.testing.assert_close(states.deter[0], start.deter)
    torch.testing.assert_close(actions[2], torch.tanh(states.deter[2, :, :3]))


def test_zeros_initial_for_v2():
    rssm = make(initial="zeros", unimix=0.0)
    assert float(rssm.initial(2).deter.abs().sum()) == 0.0
    with pytest.raises(ValueError, match="allowed"):
        make(initial="random")


def test_free_bits_clip_each_element_before_averaging():
    dyn, rep = torch.tensor([[0.5, 2.0]]), torch.tensor([[0.25, 3.0]])
    total, dyn_loss, rep_loss = kl_loss(dyn, rep, KLConfig())
    torch.testing.assert_close(dyn_loss, torch.tensor(1.5))  # mean(max(0.5, 1), max(2, 1))
    torch.testing.assert_close(rep_loss, torch.tensor(2.0))
    torch.testing.assert_close(total, torch.tensor(0.5 * 1.5 + 0.1 * 2.0))
    _, dyn_mean, _ = kl_loss(dyn, rep, KLConfig(free_mode="mean"))  # V2: free nats on the batch mean
    torch.testing.assert_close(dyn_mean, torch.tensor(1.25))


def test_kl_balancing_sends_dyn_to_the_prior_and_rep_to_the_posterior():
    torch.manual_seed(0)
    post_logits = torch.randn(3, 4, 5).log_softmax(-1).requires_grad_()
    prior_logits = torch.randn(3, 4, 5).log_softmax(-1).requires_grad_()
    post = LatentState(torch.zeros(3, 2), torch.zeros(3, 4, 5), post_logits)
    prior = LatentState(torch.zeros(3, 2), torch.zeros(3, 4, 5), prior_logits)
    dyn, rep = make().kl(post, prior)
    torch.testing.assert_close(dyn, rep)  # the same number, different gradients
    total, _, _ = kl_loss(dyn[None], rep[None], KLConfig(free=0.0))
    g_post, g_prior = torch.autograd.grad(total, [post_logits, prior_logits])
    k_post, k_prior = torch.autograd.grad(post.dist().kl(prior.dist()).mean(), [post_logits, prior_logits])
    torch.testing.assert_close(g_post, 0.1 * k_post)
    torch.testing.assert_close(g_prior, 0.5 * k_prior)


def test_kl_below_the_free_bits_gets_no_gradient():
    dyn = torch.tensor([[0.5, 3.0]], requires_grad=True)
    total, _, _ = kl_loss(dyn, dyn.detach(), KLConfig())
    (grad,) = torch.autograd.grad(total, dyn)
    torch.testing.assert_close(grad, torch.tensor([[0.0, 0.5 / 2]]))  # dyn_scale / number of elements
