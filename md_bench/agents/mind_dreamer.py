"""Mind Dreamer (MD): DreamerV3 plus Active Causal Intervention (paper Sec. 3, Algorithm 1, App. B.6).

One update is DreamerV3's world-model step, then the pieces MD adds, in Algorithm 1's order:

1. the epistemic head learns the per-step RSSM KL I of the replay batch (the shock of observing o_t);
2. the generator G(s, eps) makes a state s' from each of ``anchors`` replayed posteriors and is trained
   with a contrastive loss whose energy is Psi(s, s') = eta V_RVF(s, s') + beta V_RUF(s, s') (the slow
   relay targets), plus the manifold constraint L_mf (prior entropy after s', cycle KL through the decoder);
3. DreamerV3's actor-critic step imagines from the batch's posteriors with a fraction of them replaced by
   generated states; U(s), the critic of I with discount gamma^2, learns on that same imagination;
4. the relay functions learn by k-horizon hindsight relabelling of the replay batch, bootstrapping from the
   slow value critic and the slow U; their slow copies move every ``target_every`` updates.

Choices the paper leaves open are fields of :class:`MDConfig` (docs/mind_dreamer.md lists them); the
switches of issue 26 (online or faster slow relays, Psi normalisation, an h' check, a warm-up, a fixed-point
RUF bootstrap, ensemble I, a re-scored elite pool, Enc(Dec(s')) starts, an identity G) default to the md of
the committed runs, and every run logs the ``guard/*`` metrics that say whether its generated starts are
what the paper assumes.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch

from md_bench.errors import UserError
from md_bench.nn.actor_critic import Trajectory, critic_terms, ema_
from md_bench.nn.contrastive import hinge, weighted_info_nce
from md_bench.nn.distributions import OneHotCategorical, twohot_encode
from md_bench.nn.ensemble import DISAGREEMENTS, Ensemble, EnsembleConfig
from md_bench.nn.generator import GENERATOR_MODES, Generator, GeneratorConfig
from md_bench.nn.heads import Head, HeadConfig
from md_bench.nn.optim import OptimConfig, Optimizer
from md_bench.nn.pools import ElitePool, FifoPool
from md_bench.nn.precision import autocast
from md_bench.nn.relay import PairHead, gap_share, hindsight_pairs, relay_targets
from md_bench.nn.rssm import LatentState
from md_bench.nn.transforms import symlog

from .base import check_choices
from .dreamerv3 import DreamerV3, DreamerV3Config

__all__ = ["GUARDED", "GUARDS", "VARIANTS", "MDConfig", "MindDreamer", "MindDreamerConfig", "variant_config"]

POOLS = ("replay", "generated", "cross", "elite")

#: The guard metrics every MD run logs (metrics.jsonl keys; docs/mind_dreamer.md, "Guards"). The RUF and
#: shock keys are absent when beta = 0, the RVF key when eta = 0, the gradient share for an identity G;
#: grad_share_contrast and cycle_err_ratio come on the diagnostic updates (every ``diag_every``).
GUARDS = ("guard/cycle_err_ratio", "guard/psi_online", "guard/psi_slow", "guard/ruf_gap_share",
          "guard/rvf_gap_share", "guard/shock_var", "guard/shock_var_imagined", "guard/grad_share_contrast")


def _relay_optim() -> OptimConfig:
    return OptimConfig(lr=3e-5, eps=1e-5, clip=100.0)  # as the critics (regression to bootstrapped targets)


def _md_ensemble() -> EnsembleConfig:
    """Plan2Explore's V3-23 ensemble (8 members, LayerNorm + SiLU); presets size it like the critic."""
    return EnsembleConfig(members=8, norm="layer", act="silu")


@dataclass
class MDConfig:
    """What Mind Dreamer adds to DreamerV3 (the paper's "Mind Dreamer Specific" table and our choices)."""

    generator: GeneratorConfig = field(default_factory=GeneratorConfig)  # G(s, eps): 2 + 2 MLP layers
    relay: HeadConfig = field(default_factory=HeadConfig)  # V_RVF and V_RUF networks on [feat(s), feat(s')]
    uncertainty: HeadConfig = field(default_factory=HeadConfig)  # U(s), the gamma^2 critic of I
    epistemic: HeadConfig = field(default_factory=HeadConfig)  # I from a state (no KL in imagination)
    k: int = 15  # hindsight horizon of the relay functions (md_h5 / md_h10 / md_h15)
    eta: float = 1.0  # weight of V_RVF in Psi (0: the "without RVF" ablation; the RVF is then not trained)
    beta: float = 1.0  # weight of V_RUF in Psi (0: "without RUF"; RUF, U and the epistemic head not trained)
    contrast: str = "infonce"  # "infonce" (Sec. 3.5) or "hinge" (Algorithm 1's margin surrogate)
    temperature: float = 0.1  # InfoNCE temperature
    contrast_scale: float = 1.0  # InfoNCE scale
    margin: float = 1.0  # hinge margin m (our choice; the paper gives none)
    score_norm: str = "none"  # "none", or "replay_std": divide Psi by the std of the replay negatives' Psi
    weight_replay: float = 1.0  # InfoNCE weight of replayed-state negatives
    weight_generated: float = 0.4  # ... of the batch's other generated states
    weight_cross: float = 0.2  # ... of generated states from earlier batches
    weight_elite: float = 1.2  # ... of the elite pool (best generated states so far)
    neg_replay: int = 32  # negatives per anchor drawn from each pool (our choice)
    neg_generated: int = 16
    neg_cross: int = 16
    neg_elite: int = 16
    cross_pool: int = 1024  # size of the cross-batch pool (FIFO)
    elite_pool: int = 256  # size of the elite pool (best Psi)
    cycle_scale: float = 0.1  # L_mf cycle consistency KL[Enc(Dec(s')) || s']
    dyn_scale: float = 0.01  # L_mf dynamics coherence: entropy of p(z | s', a ~ pi)
    anchors: int = 256  # generator batch: replayed anchors per update (our choice)
    gen_fraction: float = 0.5  # share of imagination starts replaced by generated states (our choice)
    relay_pairs: int = 1024  # hindsight pairs per relay update (our choice)
    target_every: int = 100  # updates between relay target EMA steps
    target_fraction: float = 0.05  # EMA fraction of the relay targets
    wm_every: int = 1  # world-model steps once every this many updates (1: as DreamerV3, a fair comparison)
    gen_every: int = 1  # generator steps once every this many updates
    diag_every: int = 10  # updates between self-consistency diagnostics (they decode 2 x anchors states)
    relay_optim: OptimConfig = field(default_factory=_relay_optim)  # RVF and RUF (one optimiser each)
    critic_optim: OptimConfig = field(default_factory=_relay_optim)  # U and the epistemic head
    # Switches of the open choices (docs/mind_dreamer.md, "Switches"); each default is today's md.
    psi_source: str = "slow"  # G scored by the "slow" relay copies (EMA) or the "online" relay networks
    target_tau: float = 0.0  # > 0: the slow copies' time constant in updates (<= 5% of the run's); 0: off
    norm_decay: float = 0.99  # score_norm running_std: EMA decay of the replay negatives' Psi moments
    cycle_check: str = "posterior"  # "prior": cycle term + KL[Enc(Dec(s')) || p(z | h')] above free bits
    gen_warmup: int = 0  # updates over which the generated share ramps linearly from 0 to gen_fraction
    ruf_boot: str = "plain"  # "fixed_point": U starts at mean(I) / (1 - gamma^2); "fixed_level": held there
    epistemic_source: str = "kl"  # I: "kl" (RSSM KL; a head supplies it in imagination) or "ensemble"
    ensemble: EnsembleConfig = field(default_factory=_md_ensemble)  # one-step models (ensemble I only)
    elite_rescore: bool = False  # re-score the elite pool with today's Psi (each entry's own anchor)
    start_from: str = "generated"  # imagination starts: "generated" s', or "cycle": Enc(Dec(s')) at h'
    guards: bool = True  # log the guard/* metrics (docs/mind_dreamer.md); off only to time them


_CHOICES = {"contrast": ("infonce", "hinge"), "score_norm": ("none", "replay_std", "running_std"),
            "generator.mode": GENERATOR_MODES, "psi_source": ("slow", "online"),
            "cycle_check": ("posterior", "prior"), "ruf_boot": ("plain", "fixed_point", "fixed_level"),
            "epistemic_source": ("kl", "ensemble"), "start_from": ("generated", "cycle"),
            "ensemble.target": ("stoch", "deter", "feat"), "ensemble.disagreement": DISAGREEMENTS,
            "ensemble.norm": ("none", "layer"), "ensemble.act": ("elu", "silu")}


@dataclass
class MindDreamerConfig(DreamerV3Config):
    """DreamerV3's config plus the ``md`` block."""

    REFERENCE_PRESET: ClassVar[str] = "paper"  # the MD paper's hyperparameter table (App. E)

    md: MDConfig = field(default_factory=MDConfig)

    def validate(self) -> None:
        """DreamerV3's checks plus MD's allowed values and ranges."""
        super().validate()
        md = self.md
        check_choices(md, _CHOICES, prefix="agent.md.")
        if min(md.k, md.anchors, md.relay_pairs, md.wm_every, md.gen_every, md.diag_every) < 1:
            raise UserError("agent.md.k, anchors, relay_pairs, wm_every, gen_every, diag_every must be >= 1")
        if not 0.0 <= md.gen_fraction <= 1.0 or not 0.0 < md.target_fraction <= 1.0:
            raise UserError("agent.md.gen_fraction must be in [0, 1] and target_fraction in (0, 1]")
        if md.temperature <= 0 or md.target_every < 1 or md.cross_pool < 1 or md.elite_pool < 1:
            raise UserError("agent.md.temperature must be > 0; target_every, cross_pool, elite_pool >= 1")
        weights = [md.weight_replay, md.weight_generated, md.weight_cross, md.weight_elite]
        if min(weights) <= 0 or min(md.neg_replay, md.neg_generated, md.neg_cross, md.neg_elite) < 0:
            raise UserError("agent.md.weight_* must be > 0 and neg_* >= 0")
        if md.target_tau < 0 or md.gen_warmup < 0 or not 0.0 < md.norm_decay < 1.0:
            raise UserError("agent.md.target_tau and gen_warmup must be >= 0 and norm_decay in (0, 1)")
        if md.epistemic_source == "ensemble" and md.ensemble.members < 2:
            raise UserError("agent.md.ensemble.members must be at least 2 (disagreement needs two models)")

    @classmethod
    def preset(cls, name: str) -> MindDreamerConfig:
        """DreamerV3's preset with MD's networks sized alike (``tiny``: 64 units, small pools)."""
        cfg = super().preset(name)
        md, ac = cfg.md, cfg.actor_critic
        size = dict(units=ac.critic.units, layers=ac.critic.layers)
        md.relay = dataclasses.replace(md.relay, **size)
        md.uncertainty = dataclasses.replace(md.uncertainty, **size)
        md.epistemic = dataclasses.replace(md.epistemic, **size)
        md.generator = dataclasses.replace(md.generator, units=cfg.world_model.rssm.hidden)
        md.ensemble = dataclasses.replace(md.ensemble, **size)
        if name == "tiny":
            md.generator = dataclasses.replace(md.generator, units=64, noise=8)
            md.ensemble = dataclasses.replace(md.ensemble, members=4)  # as plan2explore's tiny ensemble
            md.anchors, md.relay_pairs, md.cross_pool, md.elite_pool = 64, 256, 256, 64
            md.neg_replay, md.neg_generated, md.neg_cross, md.neg_elite = 16, 8, 8, 8
        cfg.validate()
        return cfg


def variant_config(name: str, **changes: Any) -> type[MindDreamerConfig]:
    """A config class whose presets set ``changes`` in the ``md`` block (the paper's variants, ablations)."""

    class Variant(MindDreamerConfig):
        @classmethod
        def preset(cls, preset_name: str) -> MindDreamerConfig:
            cfg = super().preset(preset_name)
            cfg.md = _changed(cfg.md, changes)
            cfg.validate()
            return cfg

    Variant.__name__ = Variant.__qualname__ = f"MindDreamerConfig_{name}"
    settings = ", ".join(f"md.{k}={v}" for k, v in changes.items())
    Variant.__doc__ = f"Mind Dreamer variant {name!r}: {settings}."
    return Variant


def _changed(md: MDConfig, changes: dict[str, Any]) -> MDConfig:
    """``md`` with ``changes`` set; a key ``part.field`` sets a field of a sub-config (``generator.mode``)."""
    for key, value in changes.items():
        part, _, name = key.partition(".")
        value = dataclasses.replace(getattr(md, part), **{name: value}) if name else value
        md = dataclasses.replace(md, **{part: value})
    return md


#: The switches of ``md_guarded``, each one's reason in docs/mind_dreamer.md ("md_guarded").
GUARDED: dict[str, Any] = {
    "psi_source": "online",  # Psi from the relay networks that learn, not copies lagging by ~2,000 updates
    "score_norm": "replay_std",  # Psi / T in InfoNCE on a fixed scale, whatever the return scale
    "cycle_check": "prior",  # h' checked too: the world model's prior at h' must agree with Enc(Dec(s'))
    "gen_warmup": 500,  # no generated starts before the model and the relays mean anything
    "ruf_boot": "fixed_level",  # U's level held where the gap j cancels from the RUF target
    "elite_rescore": True,  # hard negatives ranked by today's Psi
    "start_from": "cycle",  # imagination starts from posterior features of s' (Algorithm 1, line 13)
}

VARIANTS: dict[str, dict[str, Any]] = {
    "md": {},
    "md_h5": {"k": 5},
    "md_h10": {"k": 10},
    "md_h15": {"k": 15},
    "md_no_rvf": {"eta": 0.0},
    "md_no_ruf": {"beta": 0.0},
    "md_no_mf": {"cycle_scale": 0.0, "dyn_scale": 0.0},
    # The paper read literally (docs/mind_dreamer.md): Algorithm 1 starts every imagination from generated
    # states; Sec. 3.5 and App. D update the world model less often than G (every 2nd update, the smallest
    # separation; the paper gives no number); Psi normalised by the replay negatives' std in InfoNCE.
    "md_literal": {"gen_fraction": 1.0, "wm_every": 2, "score_norm": "replay_std"},
    # The oracle ladder's MD arms (issue 25, item 4) and the guarded configuration (issue 26).
    "md_identity_g": {"generator.mode": "identity"},  # G(s) = s with z resampled: what does a learned G add?
    "md_online_psi": {"psi_source": "online"},  # G scored by the online relay networks
    "md_guarded": GUARDED,
    # The ladder's placebo (issue 25, declared 2026-12-24 before it ran): every learner MD adds trains, but no
    # start is generated, so the actor and critic imagine from replay as DreamerV3's do and nothing MD
    # learns feeds back; it differs from DreamerV3 by its random-number stream and its compute alone.
    "md_no_gen": {"gen_fraction": 0.0},
}


class MindDreamer(DreamerV3):
    """The Mind Dreamer agent: DreamerV3's networks and learners plus G, RVF, RUF, U and the pools."""

    def __init__(self, cfg: MindDreamerConfig, obs_space: Any, act_space: Any, device: torch.device | str):
        super().__init__(cfg, obs_space, act_space, device)
        md, rssm, feat = cfg.md, self.wm.rssm, self.wm.feat_dim
        self.generator = Generator(rssm.deter_dim, rssm.cfg.stoch, rssm.cfg.classes, md.generator)
        self.rvf, self.ruf = PairHead(feat, md.relay), PairHead(feat, md.relay)
        self.rvf_target = copy.deepcopy(self.rvf).requires_grad_(False)
        self.ruf_target = copy.deepcopy(self.ruf).requires_grad_(False)
        self.uncertainty = Head(feat, md.uncertainty)
        self.uncertainty_slow = copy.deepcopy(self.uncertainty).requires_grad_(False)
        self.epistemic = Head(feat, md.epistemic)
        self.cross_pool = FifoPool(md.cross_pool, feat)
        self.elite_pool = ElitePool(md.elite_pool, feat, keep_anchors=md.elite_rescore)
        # Switched-on parts only, built last: the default agent draws the same initial weights as before.
        if md.score_norm == "running_std":
            self.register_buffer("psi_moments", torch.zeros(3))  # EMA of Psi, Psi^2, and the debias weight
        if md.epistemic_source == "ensemble":
            in_dim = feat + (self.wm.action_dim if md.ensemble.action_cond else 0)
            out_dim = {"stoch": rssm.cfg.stoch * rssm.cfg.classes, "deter": rssm.deter_dim, "feat": feat}
            self.ensemble = Ensemble(in_dim, out_dim[md.ensemble.target], md.ensemble)
        self.to(self.device)
        self.gen_opt = Optimizer(self.generator.parameters(), md.generator.optim)
        # One optimiser (and one global clip) each: RVF's returns and RUF's shocks have unrelated scales.
        self.rvf_opt = Optimizer(self.rvf.parameters(), md.relay_optim)
        self.ruf_opt = Optimizer(self.ruf.parameters(), md.relay_optim)
        self.uncertainty_opt = Optimizer(self.uncertainty.parameters(), md.critic_optim)
        self.epistemic_opt = Optimizer(self.epistemic.parameters(), md.critic_optim)
        if md.epistemic_source == "ensemble":
            self.ensemble_opt = Optimizer(self.ensemble.parameters(), md.ensemble.optim)
        weights = [md.weight_replay, md.weight_generated, md.weight_cross, md.weight_elite]  # order: POOLS
        self.register_buffer("_pool_weights", torch.tensor(weights, device=self.device), persistent=False)

    # --- the update -------------------------------------------------------------------------------------

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Algorithm 1: world model, generator, policy (+ U) from generated starts, relay functions."""
        md = self.cfg.md
        out, metrics = self.world_model_step(batch, learn=self.updates % md.wm_every == 0)
        post = out.post.detach()
        flat = post.map(lambda x: x.flatten(0, 1))
        uses_ruf = md.beta != 0.0
        shock = out.kl  # I of each replay row: the RSSM KL of observing it, or the ensemble's disagreement
        with autocast(self.device, self.cfg.precision):
            if uses_ruf:
                if md.epistemic_source == "ensemble":
                    shock, ensemble_metrics = self._ensemble_step(post, batch)
                    metrics.update(ensemble_metrics)
                if md.ruf_boot == "fixed_point" and self.updates == 0:
                    self._fixed_point_init(shock, batch["is_first"])
                if md.epistemic_source == "kl":
                    metrics.update(self._epistemic_step(flat, out.kl.flatten(), batch["is_first"].flatten()))
                if md.guards:  # I's between-state variance on replay (the free-bits floor makes it small)
                    metrics["guard/shock_var"] = shock.float()[~batch["is_first"].bool()].var()
            if self.updates % md.gen_every == 0:
                metrics.update(self._generator_step(flat))
            start, generated = self._mixed_starts(flat)
        start_cont = torch.where(generated, 1.0, 1.0 - batch["is_terminal"].float().flatten())
        traj, ac_metrics = self.policy_step(start, start_cont, generated)
        metrics.update(ac_metrics)
        with autocast(self.device, self.cfg.precision):
            if uses_ruf:
                metrics.update(self._uncertainty_step(traj))
            metrics.update(self._relay_step(post, batch, shock))
            if self.updates % md.diag_every == 0:
                metrics.update(self._consistency(flat, traj))
        self.updates += 1
        if self.updates % md.target_every == 0:
            fraction = self.target_fraction()
            ema_(self.rvf_target, self.rvf, fraction)
            ema_(self.ruf_target, self.ruf, fraction)
        metrics["md/gen_share"] = generated.float().mean()
        return metrics

    def target_fraction(self) -> float:
        """EMA fraction of the slow relay copies per step: ``target_fraction``, or the one of ``target_tau``.

        With a time constant tau (updates), each step every ``target_every`` updates moves the copies by
        1 - exp(-target_every / tau), so after n updates exp(-n / tau) of the old weights remain.
        """
        md = self.cfg.md
        return md.target_fraction if md.target_tau <= 0 else 1.0 - math.exp(-md.target_every / md.target_tau)

    def gen_share_now(self) -> float:
        """Share of imagination starts generated now: ``gen_fraction``, ramped up over ``gen_warmup``."""
        md = self.cfg.md
        if md.gen_warmup <= 0:
            return md.gen_fraction
        return md.gen_fraction * min(1.0, self.updates / md.gen_warmup)

    def _ensemble_inputs(self, feat: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """[h_t, z_t, a_t] (or [h_t, z_t] without ``action_cond``), as Plan2Explore's ensemble sees them."""
        if not self.cfg.md.ensemble.action_cond:
            return feat
        return torch.cat([feat, action.to(feat.dtype)], -1)

    def _ensemble_step(self, post: LatentState,
                       batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Fit the ensemble to (s_t, a_t) -> s_{t+1}; I [B, T] with row t+1 the disagreement at (s_t, a_t).

        Row t+1 holds the novelty of observing s_{t+1}, as the RSSM KL of that row does (row 0: zero; the
        relay targets read rows t+1 .. t+j only, and drop pairs across episode starts).
        """
        feat = post.feat()
        target = {"stoch": lambda: post.stoch.flatten(-2), "deter": lambda: post.deter,
                  "feat": lambda: feat}[self.cfg.md.ensemble.target]()
        inputs = self._ensemble_inputs(feat[:, :-1], self.wm.action_input(batch["action"])[:, :-1])
        loss = self.ensemble.loss(inputs, target[:, 1:], mask=~batch["is_first"][:, 1:].bool())
        grad = self.ensemble_opt.step(loss)
        with torch.no_grad():
            disag = self.ensemble.reward(inputs)
        shock = torch.cat([torch.zeros_like(disag[:, :1]), disag], 1)
        return shock, {"loss/ensemble": loss.detach(), "grad_norm/ensemble": grad,
                       "md/shock": disag[~batch["is_first"][:, 1:].bool()].mean()}

    @torch.no_grad()
    def _fixed_point_init(self, shock: torch.Tensor, is_first: torch.Tensor) -> None:
        """Start U (and its slow copy) at mean(I) / (1 - gamma^2), the epistemic head at mean(I).

        That is U's fixed point for a constant shock, where the RUF target sum_{i<j} gamma^2i I +
        gamma^2j U no longer depends on the gap j. Called once, at the first update (on its replay batch).
        """
        keep = ~is_first.bool()
        if not keep.any():
            return
        mean = float(shock.float()[keep].mean())
        level = mean / (1.0 - self.ac.cfg.discount ** 2)
        _set_constant(self.uncertainty, level)
        _set_constant(self.uncertainty_slow, level)
        if self.cfg.md.epistemic_source == "kl":
            _set_constant(self.epistemic, mean)

    def _epistemic_step(self, flat: LatentState, kl: torch.Tensor,
                        is_first: torch.Tensor) -> dict[str, torch.Tensor]:
        """The head that supplies I in imagination learns the replay KL (as the reward head, rewards).

        Rows with ``is_first`` (episode starts and the forced first row of every replay window) are left
        out: their prior comes from the initial state, so their KL is not a transition's shock.
        """
        keep = ~is_first.bool()
        per_row = self.epistemic(flat.feat()).loss(kl.float())
        loss = (per_row * keep).sum() / keep.sum().clamp(min=1)
        return {"loss/epistemic": loss.detach(), "md/shock": kl.float().mean(),
                "grad_norm/epistemic": self.epistemic_opt.step(loss)}

    def score(self, anchor: torch.Tensor, target: torch.Tensor, source: str | None = None) -> torch.Tensor:
        """Psi(s, s') = eta V_RVF + beta V_RUF for broadcastable feats.

        ``source``: the "slow" relay targets or the "online" relay networks (default ``md.psi_source``).
        Scoring by the online networks leaves them no gradient (each optimiser backprops into its own
        parameters only).
        """
        md = self.cfg.md
        rvf, ruf = (self.rvf, self.ruf) if (source or md.psi_source) == "online" else (self.rvf_target,
                                                                                      self.ruf_target)
        psi = torch.zeros(torch.broadcast_shapes(anchor.shape, target.shape)[:-1], device=anchor.device)
        if md.eta:
            psi = psi + md.eta * rvf(anchor, target).pred().float()
        if md.beta:
            psi = psi + md.beta * ruf(anchor, target).pred().float()
        return psi

    def _anchors(self, flat: LatentState, n: int) -> LatentState:
        index = torch.randint(0, flat.deter.shape[0], (n,), device=self.device)
        return flat.map(lambda x: x[index])

    def _negatives(self, flat: LatentState,
                   gen_feat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Negative feats [M, F] shared by all anchors, their pool index [M] (see ``POOLS``), and ``own``.

        ``own`` [N, M] is True where a generated negative is that anchor's own positive (masked out).
        """
        md = self.cfg.md
        drawn = torch.randint(0, gen_feat.shape[0], (md.neg_generated,), device=self.device)
        parts = [self._anchors(flat, md.neg_replay).feat(), gen_feat[drawn],
                 self.cross_pool.sample(md.neg_cross), self.elite_pool.sample(md.neg_elite)]
        pool = torch.cat([torch.full((p.shape[0],), i, device=self.device) for i, p in enumerate(parts)])
        source = torch.full_like(pool, -1)
        source[pool == 1] = drawn
        own = source[None] == torch.arange(gen_feat.shape[0], device=self.device)[:, None]
        return torch.cat([p.to(gen_feat.dtype) for p in parts]), pool, own

    def _generator_step(self, flat: LatentState) -> dict[str, torch.Tensor]:
        """Contrastive score loss + L_mf on G's states from replayed anchors; only G's parameters move.

        An identity G (``generator.mode=identity``) has nothing to learn: the same terms are evaluated
        without a graph, for its metrics and pools.
        """
        md = self.cfg.md
        learn = md.generator.mode != "identity"
        anchor = self._anchors(flat, md.anchors)
        with torch.set_grad_enabled(learn):
            gen = self.generator(anchor)
            anchor_feat, gen_feat = anchor.feat(), gen.feat()
            pos = self.score(anchor_feat, gen_feat)
            negs, pool, own = self._negatives(flat, gen_feat.detach())
            with torch.no_grad():
                neg = self.score(anchor_feat[:, None], negs[None])  # [N, M]; negatives are a fixed baseline
                scale = self._psi_scale(neg[:, pool == 0])
                neg = neg.masked_fill(own, -float("inf"))  # an anchor's own positive is no negative of it
            if md.contrast == "infonce":
                weights = self._pool_weights[pool]
                contrast = weighted_info_nce(pos / scale, neg / scale, weights, md.temperature)
            else:
                contrast = hinge(pos / scale, neg / scale, md.margin)
            contrast = md.contrast_scale * contrast.mean()
            dyn, cycle, prior_excess = self._manifold_parts(gen)
            if prior_excess is None:
                manifold = md.dyn_scale * dyn.mean() + md.cycle_scale * cycle.mean()
            else:
                manifold = md.dyn_scale * dyn.mean() + md.cycle_scale * (cycle + prior_excess).mean()
            loss = contrast + manifold
        metrics = {}
        if learn:
            if md.guards and self.updates % md.diag_every == 0:
                metrics["guard/grad_share_contrast"] = self._grad_share(contrast, manifold)
            metrics["grad_norm/generator"] = self.gen_opt.step(loss)
        if md.elite_rescore:
            self.elite_pool.rescore(self.score)
        self.cross_pool.add(gen_feat.detach())
        anchors = anchor_feat.detach() if md.elite_rescore else None
        self.elite_pool.add(gen_feat.detach(), pos.detach(), anchors)
        metrics.update({"loss/generator": loss.detach(), "loss/contrast": contrast.detach(),
                        "loss/manifold": manifold.detach(), "md/prior_entropy": dyn.detach().mean(),
                        "md/cycle_kl": cycle.detach().mean(), "md/psi_generated": pos.detach().mean(),
                        "md/psi_replay": neg[:, pool == 0].mean()})
        if prior_excess is not None:
            metrics["md/cycle_prior_excess"] = prior_excess.detach().mean()
        if md.score_norm != "none":
            metrics["md/psi_scale"] = scale
        if md.guards:  # the other relay source's Psi of the same positives: no backward, N pair evaluations
            with torch.no_grad():
                other = self.score(anchor_feat, gen_feat, "slow" if md.psi_source == "online" else "online")
            online, slow = (pos, other) if md.psi_source == "online" else (other, pos)
            metrics["guard/psi_online"] = online.detach().mean()
            metrics["guard/psi_slow"] = slow.detach().mean()
        return metrics

    @torch.no_grad()
    def _psi_scale(self, replay: torch.Tensor) -> torch.Tensor:
        """What Psi is divided by in the contrast: 1, the replay negatives' std, or its running estimate.

        ``running_std`` keeps debiased EMAs (decay ``norm_decay``) of the replay negatives' Psi and Psi^2:
        psi_moments = (EMA Psi, EMA Psi^2, 1 - decay^n), so the first step's scale is that batch's std.
        """
        md = self.cfg.md
        if md.score_norm == "replay_std":
            return replay.std().clamp(min=1e-3)
        if md.score_norm == "running_std":
            moments, decay = self.psi_moments, md.norm_decay
            batch = torch.stack([replay.mean(), (replay ** 2).mean(), torch.ones((), device=replay.device)])
            moments.mul_(decay).add_((1.0 - decay) * batch.float())
            mean, square = moments[0] / moments[2], moments[1] / moments[2]
            return (square - mean ** 2).clamp(min=0.0).sqrt().clamp(min=1e-3)
        return torch.ones((), device=self.device)

    def _grad_share(self, contrast: torch.Tensor, manifold: torch.Tensor) -> torch.Tensor:
        """|grad_theta contrast| / (|grad_theta contrast| + |grad_theta L_mf|) on G's parameters, 0-dim.

        Two extra backward passes into G's parameters (graph kept for the step that follows), so it runs
        on the diagnostic updates only (every ``diag_every``).
        """
        def norm(term: torch.Tensor) -> torch.Tensor:
            total = torch.zeros((), device=self.device)
            if not term.requires_grad:
                return total
            grads = torch.autograd.grad(term, self.gen_opt.params, retain_graph=True, allow_unused=True)
            for grad in grads:
                if grad is not None:
                    total = total + (grad.float() ** 2).sum()
            return total.sqrt()

        share_contrast, share_manifold = norm(contrast), norm(manifold)
        return share_contrast / (share_contrast + share_manifold).clamp(min=1e-12)

    def manifold_terms(self, state: LatentState) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-state (prior entropy after s' under pi's action, cycle term), both [N].

        The entropy is of p(z | h') with h' = f(s', a), a ~ pi(s') (detached: L_mf trains G, not pi). The
        cycle decodes s' to an observation (the decoder's mean), re-encodes it into a posterior at the same
        deterministic state and compares that with the generated categoricals: KL[Enc(Dec(s')) || s'];
        with ``cycle_check=prior`` plus the excess over free bits of KL[Enc(Dec(s')) || p(z | h')].
        """
        entropy, cycle, prior_excess = self._manifold_parts(state)
        return entropy, cycle if prior_excess is None else cycle + prior_excess

    def _manifold_parts(self, state: LatentState) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """(entropy, KL[Enc(Dec(s')) || s'], the h' check or None), each [N]; see :meth:`manifold_terms`.

        The h' check (``cycle_check=prior``) asks whether the world model at h' would have predicted what s'
        decodes to: KL[q(z | h', Enc(Dec(s'))) || p(z | h')], the world model's own dynamics KL, counted
        above its free bits (replay posteriors sit mostly below them, so states like the data cost nothing).
        """
        action = self.ac.actor(state.feat().detach()).sample().detach()
        entropy = self.wm.rssm.img_step(state, action).dist().entropy()
        cycle_dist = self.cycle_posterior(state).dist()
        cycle = cycle_dist.kl(state.dist())
        if self.cfg.md.cycle_check != "prior":
            return entropy, cycle, None
        free = self.cfg.world_model.kl.free
        prior_kl = cycle_dist.kl(self._prior_dist(state.deter))
        return entropy, cycle, prior_kl.clamp(min=free) - free

    def _prior_dist(self, deter: torch.Tensor) -> OneHotCategorical:
        """p(z | h) of the world model's RSSM, without drawing a sample."""
        rssm = self.wm.rssm
        return rssm._dist(rssm.img_logits(rssm.img_out(deter)))

    def cycle_posterior(self, state: LatentState) -> LatentState:
        """Enc(Dec(s)): the posterior at s's deterministic state given the decoded observation."""
        decoded = self.wm.decode(state).pred()
        return self.wm.rssm.posterior(state.deter, self.wm.encoder(decoded))

    @torch.no_grad()
    def _mixed_starts(self, flat: LatentState) -> tuple[LatentState, torch.Tensor]:
        """The B x T posteriors with a :meth:`gen_share_now` share replaced by G(s, eps) of themselves."""
        n = flat.deter.shape[0]
        generated = torch.rand(n, device=self.device) < self.gen_share_now()
        if not generated.any():
            return flat, generated
        gen = self.generator(flat.map(lambda x: x[generated]))
        if self.cfg.md.start_from == "cycle":  # "posterior features of s'": z re-inferred from Dec(s') at h'
            gen = self.cycle_posterior(gen)
        start = flat.map(lambda x: x.clone())
        for full, part in zip(start, gen, strict=True):
            full[generated] = part.to(full.dtype)
        return start, generated

    def _uncertainty_step(self, traj: Trajectory) -> dict[str, torch.Tensor]:
        """U learns lambda-returns of the predicted shock on the policy's imagination, discount gamma^2."""
        ac = self.ac.cfg
        discount = ac.discount ** 2
        with torch.no_grad():
            if self.cfg.md.epistemic_source == "ensemble":  # the disagreement at (s_t, a_t): I of s_{t+1}
                shock = self.ensemble.reward(self._ensemble_inputs(traj.feat[:-1], traj.action[:-1]))
            else:
                shock = self.epistemic(traj.feat[1:]).pred().float()
            weight = (torch.cumprod(discount * traj.cont, 0) / discount)[:-1]
        _, loss, mets = critic_terms(self.uncertainty, self.uncertainty_slow, None, traj, shock, weight,
                                     discount, ac)
        grad = self.uncertainty_opt.step(loss)
        ema_(self.uncertainty_slow, self.uncertainty, ac.slow_fraction)
        metrics = {"loss/uncertainty": loss.detach(), "md/uncertainty": mets["value/mean"],
                   "grad_norm/uncertainty": grad}
        if self.cfg.md.guards:  # between-state variance of the I that U learns, over imagined states
            metrics["guard/shock_var_imagined"] = shock.var()
        return metrics

    def _relay_step(self, post: LatentState, batch: dict[str, torch.Tensor],
                    kl: torch.Tensor) -> dict[str, torch.Tensor]:
        """k-horizon hindsight relabelling of the replay batch with non-recursive slow bootstraps."""
        md, ac = self.cfg.md, self.ac.cfg
        if not md.eta and not md.beta:
            return {}
        feat = post.feat()
        size, length = feat.shape[:2]
        b, t, j = hindsight_pairs(size, length, md.k, md.relay_pairs, device=self.device)
        anchor, target = feat[b, t], feat[b, t + j]
        flags = batch["is_first"].bool(), batch["is_terminal"].bool()
        metrics: dict[str, torch.Tensor] = {}
        value_slow = self.ac.slow_critics["extr"]
        streams = [(md.eta, "rvf", self.rvf, batch["reward"].float(), value_slow, ac.discount),
                   (md.beta, "ruf", self.ruf, kl.float(), self.uncertainty_slow, ac.discount ** 2)]
        for weight, name, net, signal, slow, discount in streams:
            if not weight:
                continue
            with torch.no_grad():
                boot = slow(feat).pred().float()
                if name == "ruf" and md.ruf_boot == "fixed_level":
                    boot, metrics["md/ruf_level"] = self._fixed_level(boot, signal, flags[0])
                ret, valid = relay_targets(signal, boot, *flags, b, t, j, discount)
            term = (net(anchor, target).loss(ret) * valid).sum() / valid.sum().clamp(min=1)
            metrics[f"loss/{name}"] = term.detach()
            metrics[f"md/{name}_target"] = ret.mean()
            if md.guards:  # how much of the target the gap j alone explains (1: "how far", not "where")
                metrics[f"guard/{name}_gap_share"] = gap_share(ret, j, valid)
            metrics[f"grad_norm/{name}"] = getattr(self, f"{name}_opt").step(term)
        return metrics

    @torch.no_grad()
    def _consistency(self, flat: LatentState, traj: Trajectory) -> dict[str, torch.Tensor]:
        """E||p(z | s) - p(z | Enc(Dec(s)))|| of generated states and of imagined ones (the paper's 43.5x).

        The deterministic part is shared by construction, so the error is the L2 distance between the
        flattened categorical probabilities of the state and of its cycle posterior.
        """
        gen = self.generator(self._anchors(flat, self.cfg.md.anchors))
        imagined = self._anchors(traj.state.map(lambda x: x[1:].flatten(0, 1)), gen.deter.shape[0])
        out = {}
        for name, state in (("generated", gen), ("imagined", imagined)):
            probs = state.dist().probs.flatten(-2)
            cycle = self.cycle_posterior(state).dist().probs.flatten(-2)
            out[f"md/cycle_err_{name}"] = (probs - cycle).norm(dim=-1).mean()
        if self.cfg.md.guards:  # the paper: 43.5x lower for generated states (a ratio of 0.023)
            out["guard/cycle_err_ratio"] = out["md/cycle_err_generated"] / out["md/cycle_err_imagined"].clamp(
                min=1e-12)
        return out

    def _fixed_level(self, boot: torch.Tensor, shock: torch.Tensor,
                     is_first: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """U's bootstrap values [B, T] moved so that their batch mean is mean(I) / (1 - gamma^2); the level.

        U keeps its differences between states; only its level is replaced by the fixed point of this
        batch's mean shock (non-first rows), so a constant shock gives the same RUF target at every gap j
        however far U itself has converged (``fixed_point`` sets the level once, and the shock moves on).
        """
        keep = ~is_first.bool()
        level = shock.float()[keep].mean() / (1.0 - self.ac.cfg.discount ** 2)
        return boot - boot.mean() + level, level

    # --- state ------------------------------------------------------------------------------------------

    def get_extra_state(self) -> dict[str, Any]:
        """DreamerV3's extra state plus MD's optimisers."""
        state = super().get_extra_state()
        state.update(gen_opt=self.gen_opt.state_dict(), rvf_opt=self.rvf_opt.state_dict(),
                     ruf_opt=self.ruf_opt.state_dict(),
                     uncertainty_opt=self.uncertainty_opt.state_dict(),
                     epistemic_opt=self.epistemic_opt.state_dict())
        if self.cfg.md.epistemic_source == "ensemble":
            state["ensemble_opt"] = self.ensemble_opt.state_dict()
        return state

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`get_extra_state` saved."""
        super().set_extra_state(state)
        self.gen_opt.load_state_dict(state["gen_opt"])
        if "relay_opt" in state:  # a checkpoint from before RVF and RUF had an optimiser each
            n = len(self.rvf_opt.params)
            state = {**state, "rvf_opt": _split_adam(state["relay_opt"], 0, n),
                     "ruf_opt": _split_adam(state["relay_opt"], n, len(self.ruf_opt.params))}
        self.rvf_opt.load_state_dict(state["rvf_opt"])
        self.ruf_opt.load_state_dict(state["ruf_opt"])
        self.uncertainty_opt.load_state_dict(state["uncertainty_opt"])
        self.epistemic_opt.load_state_dict(state["epistemic_opt"])
        if self.cfg.md.epistemic_source == "ensemble":
            self.ensemble_opt.load_state_dict(state["ensemble_opt"])


def _split_adam(state: dict[str, Any], first: int, count: int) -> dict[str, Any]:
    """The part of a one-group torch optimiser state that belongs to parameters first .. first + count - 1."""
    (group,) = state["param_groups"]
    params = group["params"][first:first + count]
    return {"state": {i: state["state"][p] for i, p in enumerate(params) if p in state["state"]},
            "param_groups": [{**group, "params": list(range(count))}]}


@torch.no_grad()
def _set_constant(head: Head, value: float) -> None:
    """Make ``head`` predict ``value`` for every input: zero output weights, the value in the bias.

    A two-hot head puts (almost) all its mass on the two bins whose average is ``value``; the other bins
    keep a small probability (1e-8 before normalisation), so the head can still learn to move off them.
    """
    head.out.weight.zero_()
    kind = head.cfg.dist
    if kind.endswith("twohot"):
        x = torch.tensor(value, device=head.bins.device)
        weights = twohot_encode(symlog(x) if kind == "symlog_twohot" else x, head.bins)
        head.out.bias.copy_(torch.log(weights.clamp(min=1e-8)))
    else:
        head.out.bias.fill_(value)
