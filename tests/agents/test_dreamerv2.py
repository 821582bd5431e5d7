"""DreamerV2: presets and schedule, KL balancing, losses by hand, truncated-normal actor, slow critic copy,
kill-and-resume."""

import math

import pytest
import torch

from md_bench import agents
from md_bench.agents.dreamerv2 import DreamerV2, DreamerV2Config
from md_bench.config import apply_overrides, from_dict, to_dict
from md_bench.errors import UserError
from md_bench.nn.actor_critic import Actor
from md_bench.nn.distributions import TruncatedNormal
from md_bench.nn.rssm import LatentState, kl_loss
from tests.resume import kill_and_resume

from .test_dreamerv3_agent import BOX, DISCRETE, IMAGE, VECTOR, random_batch


def make_agent(obs_space=IMAGE, act_space=BOX, seed=0, **overrides):
    torch.manual_seed(seed)
    cfg = apply_overrides(DreamerV2Config.preset("tiny"), [f"{k}={v}" for k, v in overrides.items()])
    return DreamerV2(cfg, obs_space, act_space, torch.device("cpu"))


def test_registry_and_v2_dmc_values():
    assert agents.get("dreamerv2") == (DreamerV2, DreamerV2Config)
    cfg = DreamerV2Config.preset("paper")
    assert DreamerV2Config.preset("small") == cfg  # V2 has one DMC size
    wm, ac = cfg.world_model, cfg.actor_critic
    rssm = wm.rssm
    assert (rssm.deter, rssm.hidden, rssm.stoch, rssm.classes, rssm.unimix) == (200, 200, 32, 32, 0)
    assert (rssm.norm, rssm.act, rssm.initial, rssm.action_clip) == ("none", "elu", "zeros", 0.0)
    assert (wm.kl.dyn_scale, wm.kl.rep_scale, wm.kl.free, wm.kl.free_mode) == (0.8, 0.2, 1.0, "mean")
    dists = (wm.decoder.image_dist, wm.decoder.vector_dist, wm.reward.dist, ac.critic.dist)
    assert dists == ("gaussian", "mse", "gaussian", "gaussian") and not wm.use_cont  # V2 "mse": Normal(mu, 1)
    assert (wm.rec_scale, wm.reward_scale) == (1.0, 1.0)  # V2 loss_scales: kl 1, reward 1, image 1
    assert (ac.actor.dist, ac.actor.entropy, ac.actor.grad_cont, ac.actor.layers, ac.actor.units) == (
        "trunc_normal", 1e-4, "backprop", 4, 400)
    assert not ac.actor.baseline  # V2 dynamics backprop: -(lambda-return), no baseline
    slow = (ac.slow_target, ac.slow_every, ac.slow_fraction, ac.slowreg, ac.retnorm)
    assert slow == (True, 100, 1.0, 0.0, "none")
    assert (ac.discount, ac.lam, ac.horizon) == (0.99, 0.95, 15)
    for opt, lr in ((wm.optim, 3e-4), (ac.actor_optim, 8e-5), (ac.critic_optim, 8e-5)):
        assert (opt.lr, opt.eps, opt.clip) == (lr, 1e-5, 100.0)
        assert math.isclose(opt.lr * opt.weight_decay, 1e-6)  # V2: weights x (1 - 1e-6) per step
    agent = DreamerV2(cfg, IMAGE, BOX, "cpu")
    assert agent.wm.encoder.out_dim == 1536 and agent.wm.decoder.start_ch == 1536  # 2x2x384; 1x1x(32 x 48)
    assert from_dict(DreamerV2Config, to_dict(cfg)) == cfg
    with pytest.raises(UserError, match="dist='beta' is not allowed; choose one of: normal, trunc_normal"):
        apply_overrides(cfg, ["actor_critic.actor.dist=beta"])


def test_v2_decoder_first_layer_as_matmul_equals_the_transposed_conv():
    dec = make_agent(IMAGE, BOX).wm.decoder
    assert dec.minres == 1 and dec.start_ch == 32 * 8
    feat = torch.randn(5, dec.inp.in_features)
    grid = dec.inp(feat).reshape(5, dec.start_ch, 1, 1)
    expected = dec.net(grid).permute(0, 2, 3, 1)
    torch.testing.assert_close(dec(feat), expected, atol=1e-6, rtol=1e-5)


def _state(probs):
    logits = torch.log(torch.tensor(probs))[None, :, None, :]  # [B=1, T, S=1, K]
    zeros = torch.zeros(*logits.shape[:2], 1)
    return LatentState(zeros, torch.zeros_like(logits), logits)


def test_kl_balance_matches_hand_computed_value_and_gradient_split():
    rssm = make_agent(VECTOR, BOX).wm.rssm
    cfg = DreamerV2Config.preset("tiny").world_model.kl
    post = _state([[0.9, 0.1], [0.99, 0.01]])
    prior = _state([[0.5, 0.5], [0.1, 0.9]])
    post.logits.requires_grad_(True)
    prior.logits.requires_grad_(True)
    dyn, rep = rssm.kl(post, prior)
    k1 = 0.9 * math.log(0.9 / 0.5) + 0.1 * math.log(0.1 / 0.5)  # 0.3681
    k2 = 0.99 * math.log(0.99 / 0.1) + 0.01 * math.log(0.01 / 0.9)  # 2.2246
    torch.testing.assert_close(dyn, torch.tensor([[k1, k2]]))
    total, dyn_loss, rep_loss = kl_loss(dyn, rep, cfg)
    # free nats on the batch mean: max((k1 + k2) / 2, 1) = 1.2963, not mean(max(k, 1)) = 1.6123
    assert math.isclose(float(dyn_loss.detach()), (k1 + k2) / 2, rel_tol=1e-6)
    assert math.isclose(float(total.detach()), 0.8 * (k1 + k2) / 2 + 0.2 * (k1 + k2) / 2, rel_tol=1e-6)
    total.backward()
    plain_post, plain_prior = torch.autograd.grad(
        post.dist().kl(prior.dist()).mean(), [post.logits, prior.logits])
    torch.testing.assert_close(prior.logits.grad, 0.8 * plain_prior)  # dyn: trains the prior
    torch.testing.assert_close(post.logits.grad, 0.2 * plain_post)  # rep: trains the posterior
    below = _state([[0.9, 0.1], [0.6, 0.4]])
    low_total, _, _ = kl_loss(*rssm.kl(below, _state([[0.5, 0.5], [0.5, 0.5]])), cfg)
    assert float(low_total) == 1.0  # mean KL under 1 nat: the clipped loss is the constant 0.8 + 0.2


def test_truncated_normal_against_closed_form():
    z = math.erf(1 / math.sqrt(2))  # mass of N(0, 1) on [-1, 1]
    pdf1 = math.exp(-0.5) / math.sqrt(2 * math.pi)
    dist = TruncatedNormal(torch.zeros(1), torch.ones(1))
    torch.testing.assert_close(dist.log_prob(torch.tensor([0.5])),
                               torch.tensor([-0.125 - 0.5 * math.log(2 * math.pi) - math.log(z)]))
    entropy = math.log(math.sqrt(2 * math.pi * math.e) * z) + (-pdf1 - pdf1) / (2 * z)
    torch.testing.assert_close(dist.entropy(), torch.tensor([entropy]))  # 0.68279 (scipy: 0.6827859)
    assert float(dist.log_prob(torch.tensor([1.5]))) == -math.inf
    shifted = TruncatedNormal(torch.tensor([0.5]), torch.tensor([0.25]))
    alpha, beta = -6.0, 2.0
    phi = [math.exp(-0.5 * x * x) / math.sqrt(2 * math.pi) for x in (alpha, beta)]
    mass = 0.5 * (math.erf(beta / math.sqrt(2)) - math.erf(alpha / math.sqrt(2)))
    torch.testing.assert_close(shifted.pred(), torch.tensor([0.5 + 0.25 * (phi[0] - phi[1]) / mass]))
    torch.testing.assert_close(shifted.mode, torch.tensor([0.5]))


def test_truncated_normal_samples_are_bounded_and_reparameterised():
    torch.manual_seed(0)
    loc = torch.tensor([0.3, -0.9, 0.99]).requires_grad_(True)
    std = torch.tensor([0.5, 0.1, 2.0]).requires_grad_(True)
    n = 100_000
    samples = TruncatedNormal(loc.expand(n, 3), std.expand(n, 3)).sample()
    assert float(samples.detach().abs().max()) <= 1 - 1e-6
    dist = TruncatedNormal(loc, std)
    torch.testing.assert_close(samples.mean(0), dist.pred(), atol=0.01, rtol=0)
    grads = torch.autograd.grad(samples.mean(0).sum(), [loc, std])
    expected = torch.autograd.grad(dist.pred().sum(), [loc, std])  # d E[x] by the closed form
    for got, want in zip(grads, expected, strict=True):
        assert torch.isfinite(got).all()
        torch.testing.assert_close(got, want, atol=0.02, rtol=0)


def test_v2_actor_is_trunc_normal_with_sigmoid2_std():
    cfg = DreamerV2Config.preset("tiny").actor_critic.actor
    actor = Actor(4, 2, False, cfg)
    dist = actor.dist(torch.tensor([[0.5, 0.0, 0.0, 2.0]]))
    assert isinstance(dist, TruncatedNormal)
    torch.testing.assert_close(dist.loc, torch.tanh(torch.tensor([[0.5, 0.0]])))
    expected_std = [2 * 0.5 + 0.1, 2 / (1 + math.exp(-1.0)) + 0.1]  # 2 sigmoid(x / 2) + 0.1
    torch.testing.assert_close(dist.std, torch.tensor([expected_std]))


@pytest.mark.parametrize("obs_space,act_space", [(IMAGE, BOX), (VECTOR, DISCRETE)])
def test_update_is_finite_and_the_slow_critic_is_a_periodic_copy(obs_space, act_space):
    agent = make_agent(obs_space, act_space, **{"actor_critic.slow_every": 2})
    data = random_batch(obs_space, act_space)
    initial = [p.clone() for p in agent.ac.slow_critics.parameters()]
    metrics = agent.update(data)
    assert "loss/cont" not in metrics and "loss/critic" in metrics
    assert all(torch.isfinite(v) and v.ndim == 0 for v in metrics.values())
    assert all(torch.equal(p, q) for p, q in zip(agent.ac.slow_critics.parameters(), initial, strict=True))
    agent.update(data)  # second update: a hard copy (fraction 1)
    for slow, online in zip(agent.ac.slow_critics.parameters(), agent.ac.critics.parameters(), strict=True):
        assert torch.equal(slow, online)


FAST = ["run.steps=400", "run.checkpoint_every=200", "run.eval_every=200", "run.eval_episodes=1",
        "run.prefill=100", "run.train_ratio=32", "replay.batch_size=4", "replay.batch_length=16",
        "agent.actor_critic.horizon=5", "run.log_every=10", "run.tensorboard=false", "run.progress=false"]


def test_dreamerv2_kill_and_resume(tmp_path, monkeypatch):
    # killed at update 100, past the checkpoint at 200 env steps (50 updates)
    result = kill_and_resume(tmp_path, monkeypatch, "dreamerv2", DreamerV2, FAST, kill_at_update=100)
    resumed, reference, meta = result.resumed, result.reference, result.meta()
    assert resumed.resumed_from == 200 and resumed.env_steps == 400 and reference.env_steps == 400
    agent = torch.load(tmp_path / "run" / "checkpoint" / "agent.pt", weights_only=False)
    extra = agent["_extra_state"]
    assert extra["updates"] == meta["updates"]  # the counter went on from the checkpoint, not from 0
    actor_steps = {int(s["step"]) for s in agent["ac._extra_state"]["actor_opt"]["state"].values()}
    assert actor_steps == {meta["updates"]}  # Adam's moments were restored, not restarted


def _constant_critic(ac, value):
    """Critic and slow critic output ``value`` everywhere (zero output weights, bias = value)."""
    with torch.no_grad():
        for head in (*ac.critics.values(), *ac.slow_critics.values()):
            head.out.weight.zero_()
            head.out.bias.fill_(value)


@pytest.mark.parametrize("baseline,expected", [(False, -2.5), (True, 0.5)])
def test_v2_actor_loss_is_minus_the_lambda_return_by_hand(baseline, expected):
    # H = 2, gamma = lambda = 0.5, rewards 1 then 2, every value 4, no continue head (c = 1), entropy off:
    # R_1 = 2 + 0.5 * 4 = 4; R_0 = 1 + 0.5 * (0.5 * 4 + 0.5 * R_1) = 3; weights 1, 0.5.
    # V2 (no baseline): -(1 * 3 + 0.5 * 4) / 2 = -2.5. With V3-23's baseline: -(1 * (3 - 4) + 0) / 2 = 0.5.
    agent = make_agent(VECTOR, BOX, **{"actor_critic.horizon": 2, "actor_critic.discount": 0.5,
                                       "actor_critic.lam": 0.5, "actor_critic.actor.entropy": 0.0,
                                       "actor_critic.actor.baseline": baseline})
    _constant_critic(agent.ac, 4.0)
    out = agent.wm.loss(random_batch(VECTOR, BOX))
    start = out.post.detach().map(lambda x: x.flatten(0, 1))
    n = start.deter.shape[0]
    rewards = torch.tensor([[1.0] * n, [2.0] * n])
    _, metrics = agent.ac.update(agent.wm, start, torch.ones(n), {"extr": lambda traj: rewards})
    assert math.isclose(float(metrics["loss/actor"]), expected, abs_tol=1e-5)
    assert math.isclose(float(metrics["return/mean"]), 3.5, abs_tol=1e-5)
    # critic: -log N(R; 4, 1) = 0.5 (R - 4)^2 + 0.5 log(2 pi), weighted 1 and 0.5, averaged over H = 2
    c = 0.5 * math.log(2 * math.pi)
    assert math.isclose(float(metrics["loss/critic"]), ((0.5 + c) + 0.5 * c) / 2, abs_tol=1e-5)


def test_v2_reward_loss_is_the_normal_log_likelihood_by_hand():
    agent = make_agent(VECTOR, BOX)
    with torch.no_grad():
        agent.wm.reward.out.weight.zero_()
        agent.wm.reward.out.bias.fill_(0.5)
    batch = random_batch(VECTOR, BOX)
    metrics = agent.wm.loss(batch).metrics
    r = batch["reward"]
    expected = float((0.5 * (r - 0.5) ** 2).mean()) + 0.5 * math.log(2 * math.pi)  # -log N(r; 0.5, 1)
    assert math.isclose(float(metrics["loss/reward"]), expected, rel_tol=1e-5)
    assert not math.isclose(float(metrics["loss/reward"]), float(((r - 0.5) ** 2).mean()), rel_tol=1e-2)
