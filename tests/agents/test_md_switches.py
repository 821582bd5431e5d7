"""Mind Dreamer's switches for the paper's open choices (issue 26) and its guard metrics.

Each switch: a hand-checked case that it changes what it claims and nothing else; the guards are numerically
inert; the new algos build, update and resume exactly from a checkpoint.
"""

import math

import pytest
import torch

from md_bench import agents
from md_bench.agents import mind_dreamer as md_module
from md_bench.agents.mind_dreamer import GUARDED, GUARDS, MindDreamer
from md_bench.config import apply_overrides
from md_bench.errors import UserError
from md_bench.nn import ensemble as ensemble_module
from md_bench.nn.actor_critic import ema_
from md_bench.nn.pools import ElitePool
from md_bench.nn.relay import gap_share, relay_targets
from tests.agents.test_dreamerv3_agent import BOX, VECTOR, make_agent, random_batch, snapshot, unchanged
from tests.agents.test_mind_dreamer import _flat, make_md

SWITCH_DEFAULTS = {"psi_source": "slow", "target_tau": 0.0, "cycle_check": "posterior", "gen_warmup": 0,
                   "ruf_boot": "plain", "epistemic_source": "kl", "elite_rescore": False,
                   "start_from": "generated", "guards": True}


def _state_equal(a, b):
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    return all(torch.equal(sa[k], sb[k]) for k in sa if isinstance(sa[k], torch.Tensor))


# --- registration and defaults ----------------------------------------------------------------------------


def test_new_algos_are_registered_and_md_keeps_its_defaults():
    for name in ("md", "md_literal", "md_h5", "md_no_rvf"):
        md = agents.get(name)[1].preset("tiny").md
        assert {k: getattr(md, k) for k in SWITCH_DEFAULTS} == SWITCH_DEFAULTS, name
    assert agents.get("md_identity_g")[1].preset("paper").md.generator.mode == "identity"
    assert agents.get("md_identity_g")[1].preset("paper").md.generator.units == 1024  # preset sizes kept
    assert agents.get("md_online_psi")[1].preset("tiny").md.psi_source == "online"
    guarded = agents.get("md_guarded")[1].preset("tiny").md
    assert {k: getattr(guarded, k) for k in GUARDED} == GUARDED
    for name in ("md_identity_g", "md_online_psi", "md_guarded"):
        assert agents.get(name)[0] is MindDreamer


def test_default_state_dict_has_no_switch_buffers():
    keys = set(make_md().state_dict())
    assert not {"psi_moments", "elite_pool.anchors"} & keys
    assert not any(k.startswith("ensemble.") for k in keys)
    full = set(make_md(**{"md.score_norm": "running_std", "md.elite_rescore": True,
                          "md.epistemic_source": "ensemble"}).state_dict())
    assert {"psi_moments", "elite_pool.anchors"} <= full and any(k.startswith("ensemble.") for k in full)


def test_guards_are_numerically_inert():
    """Logging the guards changes no weight and no other metric (the committed runs stay reproducible)."""
    runs = []
    for guards in (True, False):
        agent = make_md(**{"md.guards": guards, "md.diag_every": 1})
        torch.manual_seed(3)
        rows = [agent.update(random_batch(VECTOR, BOX, seed=s)) for s in range(2)]
        runs.append((agent, rows))
    (on, rows_on), (off, rows_off) = runs
    assert _state_equal(on, off)
    for a, b in zip(rows_on, rows_off, strict=True):
        assert {k for k in a if not k.startswith("guard/")} == set(b)
        for key in b:
            assert torch.equal(a[key], b[key]), key
    assert set(GUARDS) <= set(rows_on[0]) and not any(k.startswith("guard/") for k in rows_off[0])


@pytest.mark.parametrize("item,message", [
    ("md.psi_source=fast", "agent.md.psi_source='fast' is not allowed"),
    ("md.target_tau=-1", "target_tau and gen_warmup must be >= 0"),
    ("md.norm_decay=1", "norm_decay in \\(0, 1\\)"),
    ("md.generator.mode=copy", "agent.md.generator.mode='copy' is not allowed"),
    ("md.ensemble.target=embed", "agent.md.ensemble.target='embed' is not allowed"),
])
def test_bad_switch_values_are_user_errors(item, message):
    with pytest.raises(UserError, match=message):
        apply_overrides(agents.get("md")[1].preset("tiny"), [item])


# --- guards -----------------------------------------------------------------------------------------------


def test_gap_share_by_hand():
    j = torch.tensor([1, 1, 2, 2, 3, 3])
    valid = torch.ones(6, dtype=torch.bool)
    assert float(gap_share(torch.tensor([1.0, 1.0, 2.0, 2.0, 5.0, 5.0]), j, valid)) == pytest.approx(1.0)
    assert float(gap_share(torch.tensor([0.0, 2.0, 0.0, 2.0, 0.0, 2.0]), j, valid)) == pytest.approx(0.0)
    # group means 1, 2, 3 (between variance 2/3), within +-1 (variance 1): 2/3 / (2/3 + 1) = 0.4
    target = torch.tensor([0.0, 2.0, 1.0, 3.0, 2.0, 4.0])
    assert float(gap_share(target, j, valid)) == pytest.approx(0.4)
    drop = torch.tensor([True, True, True, True, False, False])  # invalid pairs do not count
    assert float(gap_share(torch.tensor([0.0, 2.0, 1.0, 3.0, 99.0, -99.0]), j, drop)) == pytest.approx(0.2)
    assert float(gap_share(torch.full((6,), 3.0), j, valid)) == 0.0


def test_guard_values_are_what_they_say():
    agent = make_md()
    batch = random_batch(VECTOR, BOX)
    torch.manual_seed(5)
    out, _ = agent.world_model_step(batch, learn=False)  # what the update's world-model pass will see
    torch.manual_seed(5)
    metrics = agent.update(batch)  # update 0 is a diagnostic update
    for key in GUARDS:
        assert torch.isfinite(metrics[key]), key
    ratio = metrics["md/cycle_err_generated"] / metrics["md/cycle_err_imagined"]
    torch.testing.assert_close(metrics["guard/cycle_err_ratio"], ratio)
    # the slow copies start as copies of the online nets: before the first relay step both score alike
    assert float(metrics["guard/psi_slow"]) == float(metrics["guard/psi_online"])
    # untrained relays output exactly 0, so the contrast has no gradient on G: all of it is L_mf's
    assert float(metrics["guard/grad_share_contrast"]) == 0.0
    torch.testing.assert_close(metrics["guard/shock_var"], out.kl[:, 1:].var())  # rows is_first left out
    for key in ("guard/ruf_gap_share", "guard/rvf_gap_share"):
        assert 0.0 <= float(metrics[key]) <= 1.0


def test_grad_share_splits_the_generator_gradient():
    agent = make_md(**{"md.psi_source": "online"})
    with torch.no_grad():
        for p in agent.rvf.parameters():
            p.normal_(0.0, 0.3)
    _, flat = _flat(agent, random_batch(VECTOR, BOX))
    share = float(agent._generator_step(flat)["guard/grad_share_contrast"])
    assert 0.0 < share < 1.0
    no_mf = make_md(**{"md.psi_source": "online", "md.cycle_scale": 0.0, "md.dyn_scale": 0.0})
    no_mf.load_state_dict(agent.state_dict())
    assert float(no_mf._generator_step(flat)["guard/grad_share_contrast"]) == 1.0


# --- switches ---------------------------------------------------------------------------------------------


def test_target_tau_sets_the_slow_copies_time_constant(monkeypatch):
    tau, every = 20.0, 5
    agent = make_md(**{"md.target_tau": tau, "md.target_every": every})
    fraction = agent.target_fraction()
    assert fraction == pytest.approx(1 - math.exp(-every / tau))
    online, slow = torch.nn.Linear(1, 1, bias=False), torch.nn.Linear(1, 1, bias=False)
    with torch.no_grad():
        online.weight.fill_(1.0)
        slow.weight.fill_(0.0)
    for _ in range(12):  # 12 EMA steps = 60 updates: exp(-60 / 20) of the initial weight is left
        ema_(slow, online, fraction)
    assert float(slow.weight.detach()) == pytest.approx(1 - math.exp(-60 / tau))
    # today's md: 0.05 every 100 updates, so after the cpu run's 2,187 updates 0.95^21 = 34% is left
    assert make_md().target_fraction() == 0.05 and 0.95 ** (2187 // 100) == pytest.approx(0.3406, abs=1e-4)
    seen = {}
    monkeypatch.setattr(md_module, "ema_", lambda slow, online, f: seen.setdefault(id(slow), f))
    agent = make_md(**{"md.target_tau": tau, "md.target_every": 1})
    agent.update(random_batch(VECTOR, BOX))
    for copy_ in (agent.rvf_target, agent.ruf_target):
        assert seen[id(copy_)] == pytest.approx(1 - math.exp(-1 / tau))


def test_online_psi_scores_with_the_online_relays_and_moves_only_g():
    agent = make_md(**{"md.psi_source": "online"})
    with torch.no_grad():
        for p in agent.rvf.parameters():
            p.normal_(0.0, 0.3)
    out, flat = _flat(agent, random_batch(VECTOR, BOX))
    feat = flat.feat()
    online = agent.rvf(feat[:4], feat[4:8]).pred() + agent.ruf(feat[:4], feat[4:8]).pred()
    torch.testing.assert_close(agent.score(feat[:4], feat[4:8]), online.float())
    assert torch.equal(agent.score(feat[:4], feat[4:8], "slow"), torch.zeros(4))  # copies at init: 0
    others = {name: snapshot(m) for name, m in agent.named_children() if name != "generator"}
    agent.zero_grad(set_to_none=True)
    metrics = agent._generator_step(flat)
    assert float(metrics["guard/psi_online"]) == float(metrics["md/psi_generated"]) != 0.0
    assert float(metrics["guard/psi_slow"]) == 0.0
    for name, module in agent.named_children():
        if name != "generator":
            assert unchanged(module, others[name]), name
            assert all(p.grad is None for p in module.parameters()), name
    assert float(metrics["guard/grad_share_contrast"]) > 0.0  # G now gets a gradient from the contrast


def test_running_std_by_hand():
    agent = make_md(**{"md.score_norm": "running_std", "md.norm_decay": 0.5})
    # step 1: EMA weights (1/2) / (1/2): mean 2, E[x^2] 5 -> std 1
    assert float(agent._psi_scale(torch.tensor([[1.0, 3.0]]))) == pytest.approx(1.0)
    # step 2: debiased weights 1/3 (old) and 2/3 (new batch [5, 7]: mean 6, E[x^2] 37)
    mean, square = (2 + 2 * 6) / 3, (5 + 2 * 37) / 3
    assert float(agent._psi_scale(torch.tensor([[5.0, 7.0]]))) == pytest.approx(math.sqrt(square - mean ** 2))
    assert torch.equal(agent.psi_moments, torch.tensor([3.5, 19.75, 0.75]))  # checkpointed with the agent


@pytest.mark.parametrize("norm", ["replay_std", "running_std"])
def test_psi_normalisation_divides_what_infonce_sees(monkeypatch, norm):
    seen = {}
    real = md_module.weighted_info_nce

    def spy(pos, neg, weight, temperature):
        seen.update(pos=pos, neg=neg, weight=weight)
        return real(pos, neg, weight, temperature)

    monkeypatch.setattr(md_module, "weighted_info_nce", spy)
    results = {}
    for name in ("none", norm):
        agent = make_md(**{"md.score_norm": name})
        with torch.no_grad():
            for p in agent.rvf_target.parameters():
                p.normal_(0.0, 0.3)
        _, flat = _flat(agent, random_batch(VECTOR, BOX))
        torch.manual_seed(0)
        metrics = agent._generator_step(flat)
        results[name] = (dict(seen), metrics)
    (raw, m_raw), (scaled, m_scaled) = results["none"], results[norm]
    scale = m_scaled["md/psi_scale"]
    replay = scaled["weight"] == 1.0  # the replay pool's weight
    torch.testing.assert_close(scaled["pos"] * scale, raw["pos"])
    torch.testing.assert_close(scaled["neg"] * scale, raw["neg"])
    spread = scaled["neg"][:, replay].std(correction=1 if norm == "replay_std" else 0)
    assert float(spread) == pytest.approx(1.0, rel=1e-4)
    assert torch.equal(m_raw["md/psi_generated"], m_scaled["md/psi_generated"])  # same states scored
    assert not torch.equal(m_raw["loss/contrast"], m_scaled["loss/contrast"])


def test_prior_cycle_check_adds_the_h_term_above_free_bits():
    batch = random_batch(VECTOR, BOX)
    terms = {}
    for check, free in (("posterior", 0.0), ("prior", 0.0), ("prior", 1e3)):
        agent = make_md(**{"md.cycle_check": check, "world_model.kl.free": free})
        _, flat = _flat(agent, batch)
        state = agent.generator(flat).map(lambda x: x.detach())
        state = state._replace(deter=state.deter.clone().requires_grad_())
        torch.manual_seed(0)
        terms[check, free] = agent.manifold_terms(state), state, agent
    (_, cycle_post), _, agent = terms["posterior", 0.0]
    (_, cycle_prior), state, _ = terms["prior", 0.0]  # the same weights and state (seed 0), h' a leaf
    posterior = agent.cycle_posterior(state)
    rssm = agent.wm.rssm
    prior_logits = rssm.img_logits(rssm.img_out(state.deter)).reshape(*state.deter.shape[:-1], rssm.cfg.stoch,
                                                                      rssm.cfg.classes)
    prior = md_module.OneHotCategorical(prior_logits, unimix=rssm.cfg.unimix, event_ndims=1)
    by_hand = posterior.dist().kl(prior)  # free bits 0: the whole KL[Enc(Dec(s')) || p(z | h')]
    torch.testing.assert_close(cycle_prior - cycle_post, by_hand)
    assert float(by_hand.detach().min()) > 0.0
    (grad,) = torch.autograd.grad(by_hand.sum(), state.deter)
    assert float(grad.abs().sum()) > 0.0  # the added term has a gradient on h'
    (_, cycle_free), _, _ = terms["prior", 1e3]  # below free bits the h' check costs nothing
    torch.testing.assert_close(cycle_free, cycle_post)


def test_gen_warmup_ramps_the_generated_share():
    agent = make_md(**{"md.gen_warmup": 100, "md.gen_fraction": 0.6})
    shares = []
    for updates in (0, 25, 100, 400):
        agent.updates = updates
        shares.append(agent.gen_share_now())
    assert shares == pytest.approx([0.0, 0.15, 0.6, 0.6])
    assert make_md(**{"md.gen_fraction": 0.6}).gen_share_now() == 0.6
    _, flat = _flat(agent, random_batch(VECTOR, BOX))
    for updates in (0, 50):
        agent.updates = updates
        torch.manual_seed(4)
        start, generated = agent._mixed_starts(flat)
        torch.manual_seed(4)
        expected = torch.rand(flat.deter.shape[0]) < agent.gen_share_now()  # the same draws, the ramp's cut
        assert torch.equal(generated, expected)
        assert torch.equal(start.deter[~generated], flat.deter[~generated])
    agent.updates = 0
    assert not agent._mixed_starts(flat)[1].any()


def test_fixed_point_bootstrap_takes_the_gap_out_of_the_ruf_target():
    agent = make_md(**{"md.ruf_boot": "fixed_point", "actor_critic.discount": 0.9})
    out, flat = _flat(agent, random_batch(VECTOR, BOX))
    shock = torch.full_like(out.kl, 0.85)
    is_first = torch.zeros_like(out.kl, dtype=torch.bool)
    is_first[:, 0] = True
    shock[is_first] = 50.0  # the forced first rows are not transitions: left out of the mean
    heads = ("uncertainty", "uncertainty_slow", "epistemic")
    others = {n: snapshot(m) for n, m in agent.named_children() if n not in heads}
    agent._fixed_point_init(shock, is_first)
    level = 0.85 / (1 - 0.81)
    feat = flat.feat()
    for head in (agent.uncertainty, agent.uncertainty_slow):
        torch.testing.assert_close(head(feat).pred(), torch.full((feat.shape[0],), level), rtol=1e-3, atol=0)
    torch.testing.assert_close(agent.epistemic(feat).pred(), torch.full((feat.shape[0],), 0.85), rtol=1e-3,
                               atol=0)
    assert all(unchanged(getattr(agent, n), snap) for n, snap in others.items())
    # a constant shock: the RUF target is the same for every gap j; with U at 0 it is a function of j alone
    size, length = shock.shape
    b, t = torch.zeros(length - 1, dtype=torch.long), torch.zeros(length - 1, dtype=torch.long)
    j = torch.arange(1, length)
    flags = torch.zeros_like(is_first), torch.zeros_like(is_first)
    boot = agent.uncertainty_slow(out.post.feat()).pred()
    target, valid = relay_targets(torch.full_like(shock, 0.85), boot, *flags, b, t, j, 0.81)
    torch.testing.assert_close(target, torch.full_like(target, level), rtol=1e-3, atol=0)
    # with U at 0 (plain) the same targets are 0.85 (1 - 0.81^j) / 0.19: a function of j alone
    plain, _ = relay_targets(torch.full_like(shock, 0.85), torch.zeros_like(boot), *flags, b, t, j, 0.81)
    torch.testing.assert_close(plain, level * (1 - 0.81 ** j.float()))
    assert float(gap_share(plain, j, valid)) == pytest.approx(1.0)
    assert float(plain.max() - plain.min()) > 0.5 * level > 100 * float(target.max() - target.min())


def test_fixed_level_holds_the_bootstrap_at_the_fixed_point(monkeypatch):
    agent = make_md(**{"md.ruf_boot": "fixed_level", "actor_critic.discount": 0.9})
    shock = torch.full((2, 8), 0.85)
    is_first = torch.zeros(2, 8, dtype=torch.bool)
    is_first[:, 0] = True
    shock[is_first] = 50.0  # not a transition's shock: left out of the level
    u = torch.arange(16.0).reshape(2, 8)  # U far from its fixed point, varying between states
    boot, level = agent._fixed_level(u, shock, is_first)
    assert float(level) == pytest.approx(0.85 / 0.19)
    torch.testing.assert_close(boot - boot.mean(), u - u.mean())  # U's differences between states kept
    assert float(boot.mean()) == pytest.approx(0.85 / 0.19)
    b, t, j = torch.zeros(7, dtype=torch.long), torch.zeros(7, dtype=torch.long), torch.arange(1, 8)
    flags = torch.zeros_like(is_first), torch.zeros_like(is_first)
    const, _ = agent._fixed_level(torch.full((2, 8), 5.0), shock, is_first)  # a constant, wrong U level
    target, _ = relay_targets(torch.full((2, 8), 0.85), const, *flags, b, t, j, 0.81)
    torch.testing.assert_close(target, torch.full_like(target, 0.85 / 0.19))  # the same at every gap j
    seen = []
    real = md_module.relay_targets
    monkeypatch.setattr(md_module, "relay_targets", lambda signal, boot, *a: seen.append(boot) or real(
        signal, boot, *a))
    batch = random_batch(VECTOR, BOX)
    metrics = agent.update(batch)
    rvf_boot, ruf_boot = seen
    assert float(ruf_boot.mean()) == pytest.approx(float(metrics["md/ruf_level"]), rel=1e-5)
    assert float(rvf_boot.abs().max()) < 1e-3  # the RVF's bootstrap (slow V, still ~0) is untouched


def test_fixed_point_init_runs_once_at_the_first_update(monkeypatch):
    calls = []
    real = MindDreamer._fixed_point_init
    monkeypatch.setattr(MindDreamer, "_fixed_point_init", lambda self, *a: calls.append(1) or real(self, *a))
    agent = make_md(**{"md.ruf_boot": "fixed_point"})
    for seed in range(2):
        agent.update(random_batch(VECTOR, BOX, seed=seed))
    assert calls == [1]
    assert float(agent.uncertainty_slow(torch.zeros(1, agent.wm.feat_dim)).pred()) > 1.0  # far from 0


def test_ensemble_i_is_plan2explores_disagreement(monkeypatch):
    agent = make_md(**{"md.epistemic_source": "ensemble"})
    assert type(agent.ensemble) is ensemble_module.Ensemble  # imported, not a copy
    assert agent.cfg.md.ensemble.members == 4
    batch = random_batch(VECTOR, BOX)
    out, _ = _flat(agent, batch)
    post = out.post.detach()
    epistemic = snapshot(agent.epistemic)
    shock, metrics = agent._ensemble_step(post, batch)
    inputs = torch.cat([post.feat()[:, :-1], agent.wm.action_input(batch["action"])[:, :-1]], -1)
    by_hand = ensemble_module.disagreement(agent.ensemble(inputs), "std")  # members' spread, after the step
    assert torch.equal(shock[:, 0], torch.zeros_like(shock[:, 0]))  # row t+1 <- (s_t, a_t)
    torch.testing.assert_close(shock[:, 1:], by_hand)
    assert "loss/ensemble" in metrics
    seen = {}
    real_targets, real_terms = md_module.relay_targets, md_module.critic_terms

    def targets(signal, *args):
        seen.setdefault("signals", []).append(signal)
        return real_targets(signal, *args)

    def terms(critic, slow, norm, traj, reward, *args):
        seen["reward"], seen["traj"] = reward, traj
        return real_terms(critic, slow, norm, traj, reward, *args)

    monkeypatch.setattr(md_module, "relay_targets", targets)
    monkeypatch.setattr(md_module, "critic_terms", terms)
    metrics = agent.update(batch)
    rvf_signal, ruf_signal = seen["signals"]
    assert torch.equal(rvf_signal, batch["reward"].float())
    assert ruf_signal.shape == batch["reward"].shape and not ruf_signal[:, 0].any()
    traj = seen["traj"]
    expected = agent.ensemble.reward(torch.cat([traj.feat[:-1], traj.action[:-1]], -1))
    torch.testing.assert_close(seen["reward"], expected)  # U learns from the disagreement in imagination
    assert "loss/epistemic" not in metrics and unchanged(agent.epistemic, epistemic)


def test_identity_generator_keeps_h_and_resamples_z():
    agent = make_md(algo="md_identity_g")
    _, flat = _flat(agent, random_batch(VECTOR, BOX))
    torch.manual_seed(2)
    gen = agent.generator(flat)
    torch.manual_seed(2)
    redrawn = flat.dist().sample()
    assert torch.equal(gen.deter, flat.deter) and torch.equal(gen.logits, flat.logits)
    assert torch.equal(gen.stoch, redrawn) and torch.equal(gen.stoch.sum(-1), torch.ones(redrawn.shape[:-1]))
    assert not torch.equal(gen.stoch, flat.stoch)  # some latents drew another class
    weights = snapshot(agent.generator)
    metrics = agent.update(random_batch(VECTOR, BOX))
    assert unchanged(agent.generator, weights) and "grad_norm/generator" not in metrics
    assert torch.isfinite(metrics["md/psi_generated"]) and torch.isfinite(metrics["guard/cycle_err_ratio"])


def test_elite_pool_rescore_by_hand():
    pool = ElitePool(2, 1, keep_anchors=True)
    pool.add(torch.tensor([[1.0], [2.0]]), torch.tensor([0.9, 0.8]), torch.tensor([[10.0], [20.0]]))
    pool.rescore(lambda anchors, states: (anchors * states).squeeze(-1) / 100)  # 0.1 and 0.4 today
    assert sorted(pool.scores.tolist()) == pytest.approx([0.1, 0.4])
    pool.add(torch.tensor([[3.0]]), torch.tensor([0.5]), torch.tensor([[30.0]]))  # beats today's 0.1
    assert sorted(pool.feats.flatten().tolist()) == [2.0, 3.0]
    assert sorted(pool.anchors.flatten().tolist()) == [20.0, 30.0]  # anchors travel with their states
    kept = ElitePool(2, 1)  # without rescoring the same offer is rejected (0.5 < 0.8, 0.9 at entry)
    kept.add(torch.tensor([[1.0], [2.0]]), torch.tensor([0.9, 0.8]))
    kept.add(torch.tensor([[3.0]]), torch.tensor([0.5]))
    assert sorted(kept.feats.flatten().tolist()) == [1.0, 2.0]
    with pytest.raises(ValueError, match="keep_anchors"):
        kept.rescore(lambda a, s: s)


def test_rescored_elite_pool_holds_todays_psi():
    agent = make_md(**{"md.elite_rescore": True})
    with torch.no_grad():
        for p in agent.rvf_target.parameters():
            p.normal_(0.0, 0.3)
    _, flat = _flat(agent, random_batch(VECTOR, BOX))
    agent._generator_step(flat)
    with torch.no_grad():  # the relay targets move: stored scores go stale until the next step re-scores
        for p in agent.rvf_target.parameters():
            p.add_(0.3 * torch.randn_like(p))
    agent._generator_step(flat)
    pool = agent.elite_pool
    held = torch.isfinite(pool.scores)
    torch.testing.assert_close(pool.scores[held], agent.score(pool.anchors[held], pool.feats[held]))


def test_cycle_starts_are_the_posterior_features_of_generated_states():
    agent = make_md(**{"md.start_from": "cycle"})
    _, flat = _flat(agent, random_batch(VECTOR, BOX))
    torch.manual_seed(6)
    start, generated = agent._mixed_starts(flat)
    torch.manual_seed(6)
    mask = torch.rand(flat.deter.shape[0]) < 0.5
    gen = agent.generator(flat.map(lambda x: x[mask]))
    cycle = agent.cycle_posterior(gen)
    assert torch.equal(generated, mask) and generated.any()
    torch.testing.assert_close(start.deter[generated], gen.deter)  # h' is G's
    torch.testing.assert_close(start.logits[generated], cycle.logits)  # z from Enc(Dec(s')) at h'
    assert torch.equal(start.stoch[generated], cycle.stoch)
    assert torch.equal(start.deter[~generated], flat.deter[~generated])


# --- the new algos: build, update, checkpoint -------------------------------------------------------------

ALGOS = [("md_identity_g", {}), ("md_online_psi", {}), ("md_guarded", {}),
         ("md", {"md.epistemic_source": "ensemble", "md.score_norm": "running_std", "md.target_tau": 50,
                 "md.ruf_boot": "fixed_point", "md.elite_rescore": True})]


@pytest.mark.parametrize("algo,overrides", ALGOS)
def test_new_algos_update_and_resume_exactly_from_a_checkpoint(tmp_path, algo, overrides):
    agent = make_md(algo=algo, **{"md.target_every": 1, **overrides})
    metrics = agent.update(random_batch(VECTOR, BOX, seed=0))
    assert all(torch.isfinite(v).all() for v in metrics.values())
    torch.save(agent.state_dict(), tmp_path / "agent.pt")
    restored = make_md(algo=algo, seed=9, **{"md.target_every": 1, **overrides})
    restored.load_state_dict(torch.load(tmp_path / "agent.pt", weights_only=False))
    assert restored.updates == 1 and _state_equal(agent, restored)
    rng = torch.get_rng_state()
    steps = agent.update(random_batch(VECTOR, BOX, seed=1))
    torch.set_rng_state(rng)
    again = restored.update(random_batch(VECTOR, BOX, seed=1))
    assert steps.keys() == again.keys()
    for key in steps:
        torch.testing.assert_close(steps[key], again[key], msg=key, rtol=0, atol=0)
    assert _state_equal(agent, restored)


def test_md_guarded_starts_without_generated_states():
    agent = make_md(algo="md_guarded")
    metrics = agent.update(random_batch(VECTOR, BOX))
    assert float(metrics["md/gen_share"]) == 0.0 and "md/cycle_prior_excess" in metrics
    assert agent.cfg.md.psi_source == "online" and len(agent.elite_pool) > 0


def test_md_no_gen_is_dreamerv3_on_another_random_stream():
    """The placebo: no start generated, and nothing MD learns reaches the world model, actor or critic."""
    placebo, dreamer = make_md(algo="md_no_gen"), make_agent(obs_space=VECTOR)
    assert placebo.cfg.md.gen_fraction == 0.0 and placebo.cfg.world_model == dreamer.cfg.world_model
    assert placebo.cfg.actor_critic == dreamer.cfg.actor_critic
    for name in ("wm", "ac"):  # DreamerV3's networks are built first, from the same seed: the same weights
        assert _state_equal(getattr(placebo, name), getattr(dreamer, name)), name
    for step in range(2):  # with the random stream reset before each update, the world models stay equal
        batch = random_batch(VECTOR, BOX, seed=step)
        torch.manual_seed(100 + step)
        metrics = placebo.update(batch)
        torch.manual_seed(100 + step)
        dreamer.update(batch)
        assert float(metrics["md/gen_share"]) == 0.0
        assert _state_equal(placebo.wm, dreamer.wm), step
    _, flat = _flat(placebo, random_batch(VECTOR, BOX, seed=5))
    start, generated = placebo._mixed_starts(flat)
    assert not generated.any() and all(torch.equal(a, b) for a, b in zip(start, flat, strict=True))
    assert "md_no_gen" in agents.ALGOS and agents.get("md_no_gen")[0] is MindDreamer
