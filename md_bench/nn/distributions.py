"""Output types of every head: one small interface so world models and learners never branch on the head kind.

Each distribution offers ``pred()`` (the point prediction in target space), ``mode``, ``loss(target)``
(negative log-likelihood up to constants, summed over event dimensions), ``sample()``, ``log_prob(x)`` and
``entropy()``. Parameters are cast to fp32 on construction so losses stay in fp32 under bf16 autocast.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F

from md_bench.nn.transforms import symexp, symlog

__all__ = [
    "MSE",
    "Bernoulli",
    "Distribution",
    "Gaussian",
    "OneHotCategorical",
    "SymlogMSE",
    "TruncatedNormal",
    "TwoHot",
    "symexp_bins",
    "symlog_bins",
    "twohot_encode",
]

Transform = Callable[[torch.Tensor], torch.Tensor]


def _identity(x: torch.Tensor) -> torch.Tensor:
    return x


def _sum_last(x: torch.Tensor, ndims: int) -> torch.Tensor:
    return x.sum(dim=tuple(range(-ndims, 0))) if ndims else x


class Distribution:
    """The interface; subclasses override what is defined for them."""

    def pred(self) -> torch.Tensor:
        """Point prediction in the target's own space."""
        raise NotImplementedError

    @property
    def mode(self) -> torch.Tensor:
        """Most likely value (straight-through for one-hot categoricals)."""
        return self.pred()

    def loss(self, target: torch.Tensor) -> torch.Tensor:
        """Per-element training loss; equals ``-log_prob(target)`` up to constants."""
        return -self.log_prob(target)

    def sample(self) -> torch.Tensor:
        """A sample, reparameterised where the distribution allows it."""
        raise NotImplementedError

    def log_prob(self, x: torch.Tensor) -> torch.Tensor:
        """Log-likelihood of ``x`` summed over event dimensions."""
        raise NotImplementedError

    def entropy(self) -> torch.Tensor:
        """Entropy summed over event dimensions."""
        raise NotImplementedError


# --- regression ---------------------------------------------------------------------------------------------


class MSE(Distribution):
    """Squared error summed over ``event_ndims`` trailing dims (V3 image decoder: sum over H, W, C)."""

    def __init__(self, mean: torch.Tensor, event_ndims: int = 0, squash: Transform = _identity,
                 unsquash: Transform = _identity):
        self.mean = mean.float()
        self.event_ndims = event_ndims
        self._squash, self._unsquash = squash, unsquash

    def pred(self) -> torch.Tensor:
        """The mean, mapped back to target space."""
        return self._unsquash(self.mean)

    def loss(self, target: torch.Tensor) -> torch.Tensor:
        """Squared error to the (squashed) target, summed over event dims."""
        return _sum_last((self.mean - self._squash(target.float())) ** 2, self.event_ndims)

    def log_prob(self, x: torch.Tensor) -> torch.Tensor:
        """Minus :meth:`loss`."""
        return -self.loss(x)

    def sample(self) -> torch.Tensor:
        """The prediction (MSE has no noise model)."""
        return self.pred()


class SymlogMSE(MSE):
    """MSE in symlog space; the prediction is symexp of the output (V3 vector decoder)."""

    def __init__(self, mean: torch.Tensor, event_ndims: int = 0):
        super().__init__(mean, event_ndims, squash=symlog, unsquash=symexp)


class Gaussian(Distribution):
    """Diagonal Normal with reparameterised samples (V2 heads; the V3 actor's Normal(tanh mu, sigma))."""

    def __init__(self, mean: torch.Tensor, std: torch.Tensor | float = 1.0, event_ndims: int = 0):
        self.mean = mean.float()
        self.std = torch.as_tensor(std, device=self.mean.device).float().expand_as(self.mean)
        self.event_ndims = event_ndims

    def pred(self) -> torch.Tensor:
        """The mean."""
        return self.mean

    def sample(self) -> torch.Tensor:
        """A reparameterised draw, mean + std * eps."""
        return self.mean + self.std * torch.randn_like(self.mean)

    def log_prob(self, x: torch.Tensor) -> torch.Tensor:
        """Normal log-density summed over event dims."""
        z = (x.float() - self.mean) / self.std
        return _sum_last(-0.5 * z**2 - torch.log(self.std) - 0.5 * math.log(2 * math.pi), self.event_ndims)

    def entropy(self) -> torch.Tensor:
        """Normal entropy summed over event dims."""
        return _sum_last(0.5 + 0.5 * math.log(2 * math.pi) + torch.log(self.std), self.event_ndims)


def _std_normal_log_pdf(z: torch.Tensor) -> torch.Tensor:
    return -0.5 * z**2 - 0.5 * math.log(2 * math.pi)


class TruncatedNormal(Distribution):
    """Normal(loc, std) truncated to [low, high]: DreamerV2's continuous actor, TruncNormal(tanh mu, sigma).

    Samples are reparameterised by the inverse CDF, x = loc + std * Phi^-1(Phi(alpha) + u Z) with
    alpha, beta the standardised bounds and Z = Phi(beta) - Phi(alpha). The CDF arithmetic runs in float64,
    and an upper-half draw is taken from the mirrored tail, -Phi^-1(Phi(-beta) + (1 - u) Z), so both tails
    keep full precision (the design assumes ``loc`` inside [low, high], as tanh guarantees). As in V2's
    ``TruncNormalDist``, samples are clipped to [low + clip, high - clip] with a straight-through gradient.
    ``mode`` is clip(loc) (TFP's TruncatedNormal mode, V2's eval action); ``pred()`` is the truncated mean.
    """

    def __init__(self, loc: torch.Tensor, std: torch.Tensor, low: float = -1.0, high: float = 1.0,
                 clip: float = 1e-6, event_ndims: int = 0):
        self.loc = loc.float()
        self.std = torch.as_tensor(std, device=self.loc.device).float().expand_as(self.loc)
        self.low, self.high, self.clip = low, high, clip
        self.event_ndims = event_ndims
        loc64, std64 = self.loc.double(), self.std.double()
        self._alpha = (low - loc64) / std64
        self._beta = (high - loc64) / std64
        self._below = torch.special.ndtr(self._alpha)  # mass below low
        self._above = torch.special.ndtr(-self._beta)  # mass above high
        self._mass = (1.0 - self._below - self._above).clamp(min=1e-300)  # Z

    @property
    def mode(self) -> torch.Tensor:
        """clip(loc, low, high)."""
        return self.loc.clamp(self.low, self.high)

    def pred(self) -> torch.Tensor:
        """The mean of the truncated distribution, loc + std (phi(alpha) - phi(beta)) / Z."""
        pdf_a = _std_normal_log_pdf(self._alpha).exp()
        pdf_b = _std_normal_log_pdf(self._beta).exp()
        return (self.loc.double() + self.std.double() * (pdf_a - pdf_b) / self._mass).float()

    def sample(self) -> torch.Tensor:
        """A reparameterised draw in [low + clip, high - clip]."""
        u = torch.rand_like(self._mass)
        tiny = torch.finfo(torch.float64).tiny
        lower_cdf = (self._below + u * self._mass).clamp(tiny, 1.0)
        upper_cdf = (self._above + (1.0 - u) * self._mass).clamp(tiny, 1.0)
        use_lower = lower_cdf <= upper_cdf
        # Each branch sees 0.5 where it is not selected, so the unused one has a finite gradient (no NaN).
        z_lower = torch.special.ndtri(torch.where(use_lower, lower_cdf, 0.5))
        z_upper = -torch.special.ndtri(torch.where(use_lower, 0.5, upper_cdf))
        z = torch.where(use_lower, z_lower, z_upper)
        x = (self.loc.double() + self.std.double() * z).float()
        if self.clip:
            clipped = x.clamp(self.low + self.clip, self.high - self.clip)
            x = x + (clipped - x).detach()
        return x

    def log_prob(self, x: torch.Tensor) -> torch.Tensor:
        """Truncated log-density summed over event dims (-inf outside [low, high])."""
        z = (x.float() - self.loc) / self.std
        logp = _std_normal_log_pdf(z) - torch.log(self.std) - torch.log(self._mass).float()
        inside = (x >= self.low) & (x <= self.high)
        return _sum_last(torch.where(inside, logp, torch.full_like(logp, -math.inf)), self.event_ndims)

    def entropy(self) -> torch.Tensor:
        """log(sqrt(2 pi e) std Z) + (alpha phi(alpha) - beta phi(beta)) / (2 Z), summed over event dims."""
        alpha, beta, mass = self._alpha, self._beta, self._mass
        pdf_a = _std_normal_log_pdf(alpha).exp()
        pdf_b = _std_normal_log_pdf(beta).exp()
        ent = (0.5 * math.log(2 * math.pi * math.e) + torch.log(self.std.double()) + torch.log(mass)
               + (alpha * pdf_a - beta * pdf_b) / (2 * mass))
        return _sum_last(ent.float(), self.event_ndims)


# --- two-hot over bins (DreamerV3 Sec. 2, "critic learning" / reward head) ----------------------------------


def _grid(num: int, low: float, high: float, device: torch.device | str | None) -> torch.Tensor:
    """Evenly spaced points; mirrored exactly around 0 when the range is symmetric and ``num`` odd."""
    if low == -high and num % 2:
        half = torch.linspace(0.0, high, num // 2 + 1, device=device)
        return torch.cat([-half[1:].flip(0), half])
    return torch.linspace(low, high, num, device=device)


def symlog_bins(num: int = 255, low: float = -20.0, high: float = 20.0,
                device: torch.device | str | None = None) -> torch.Tensor:
    """V3-23 bins: evenly spaced in symlog space; targets are symlog-ed before the two-hot encoding."""
    return _grid(num, low, high, device)


def symexp_bins(num: int = 255, low: float = -20.0, high: float = 20.0,
                device: torch.device | str | None = None) -> torch.Tensor:
    """V3-24 bins: symexp of a symmetric grid; targets are encoded in raw space."""
    return symexp(_grid(num, low, high, device))


def _twohot_parts(x: torch.Tensor, bins: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(index of the bin below ``x``, weight on it, weight on the bin above), ``x`` clipped to the range."""
    x = x.float().clamp(bins[0], bins[-1])
    below = (torch.searchsorted(bins, x.contiguous(), right=True) - 1).clamp(0, len(bins) - 2)
    w_above = ((x - bins[below]) / (bins[below + 1] - bins[below])).clamp(0.0, 1.0)
    return below, 1.0 - w_above, w_above


def twohot_encode(x: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
    """Weights on the two bins around ``x`` that sum to one and whose bin average is ``x`` (clipped to range).

    ``x`` [...] -> [..., K]: the dense target :meth:`TwoHot.loss` takes the cross-entropy to (it reads
    only the two non-zero entries).
    """
    below, w_below, w_above = _twohot_parts(x, bins)
    out = torch.zeros(*x.shape, len(bins), device=x.device, dtype=torch.float32)
    out.scatter_(-1, below.unsqueeze(-1), w_below.unsqueeze(-1))
    out.scatter_add_(-1, (below + 1).unsqueeze(-1), w_above.unsqueeze(-1))
    return out


def _bin_average(probs: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
    """Sum of probs * bins, added pairwise from the outside in when the grid is symmetric (odd K).

    Pairing bin i with bin K-1-i makes the prediction exactly 0 for symmetric (e.g. uniform) probabilities,
    so zero-initialised reward and critic heads start at exactly 0 (why danijar's TwoHot sums this way).
    """
    k = bins.shape[0]
    if k % 2 == 0:
        return (probs * bins).sum(-1)
    m = k // 2
    # split, not three slices: the same views, but its backward is one concatenation where slicing's
    # would zero-fill a [..., K] gradient per slice and add them up (same values; ~5% of a tiny update).
    lower, middle, upper = (probs * bins).split([m, 1, m], -1)
    return middle.squeeze(-1) + (lower.flip(-1) + upper).sum(-1)


class TwoHot(Distribution):
    """Categorical over fixed bins trained with two-hot cross-entropy (V3 reward and critic heads).

    ``squash`` maps targets into bin space and ``unsquash`` maps the expected bin back: symlog/symexp with
    :func:`symlog_bins` (V3-23), identity with :func:`symexp_bins` (V3-24).
    """

    def __init__(self, logits: torch.Tensor, bins: torch.Tensor, squash: Transform = symlog,
                 unsquash: Transform = symexp):
        self.logits = logits.float()
        self.bins = bins
        self._squash, self._unsquash = squash, unsquash

    @property
    def probs(self) -> torch.Tensor:
        """Softmax over the bins."""
        return torch.softmax(self.logits, -1)

    def pred(self) -> torch.Tensor:
        """The expected bin, mapped back by ``unsquash``."""
        return self._unsquash(_bin_average(self.probs, self.bins))

    def loss(self, target: torch.Tensor) -> torch.Tensor:
        """Cross-entropy to the two-hot encoding of the squashed target (V3 Eq. 10).

        Gathers the two log-probabilities the encoding weights instead of a dense product over K bins:
        the other K - 2 terms are exact zeros, so the value and gradient are those of the dense form.
        """
        below, w_below, w_above = _twohot_parts(self._squash(target.float()), self.bins)
        logp = torch.log_softmax(self.logits, -1)
        pair = logp.gather(-1, torch.stack([below, below + 1], -1))
        return -(w_below * pair[..., 0] + w_above * pair[..., 1])

    def log_prob(self, x: torch.Tensor) -> torch.Tensor:
        """Minus :meth:`loss`."""
        return -self.loss(x)

    def sample(self) -> torch.Tensor:
        """A bin drawn from the categorical, mapped back by ``unsquash``."""
        idx = torch.multinomial(self.probs.reshape(-1, self.bins.shape[0]), 1).reshape(self.logits.shape[:-1])
        return self._unsquash(self.bins[idx])

    def entropy(self) -> torch.Tensor:
        """Entropy of the bin categorical."""
        logp = torch.log_softmax(self.logits, -1)
        return -(logp.exp() * logp).sum(-1)


# --- binary and categorical ---------------------------------------------------------------------------------


class Bernoulli(Distribution):
    """Binary outcome from a logit (continue head: target 1 - is_terminal)."""

    def __init__(self, logits: torch.Tensor):
        self.logits = logits.float()

    @property
    def mean(self) -> torch.Tensor:
        """P(x = 1)."""
        return torch.sigmoid(self.logits)

    def pred(self) -> torch.Tensor:
        """1 where the logit is positive, else 0."""
        return (self.logits > 0).float()

    def loss(self, target: torch.Tensor) -> torch.Tensor:
        """Binary cross-entropy."""
        return F.binary_cross_entropy_with_logits(self.logits, target.float(), reduction="none")

    def log_prob(self, x: torch.Tensor) -> torch.Tensor:
        """Minus :meth:`loss`."""
        return -self.loss(x)

    def sample(self) -> torch.Tensor:
        """A 0/1 draw."""
        return torch.bernoulli(self.mean)

    def entropy(self) -> torch.Tensor:
        """Binary entropy."""
        p = self.mean
        return F.binary_cross_entropy_with_logits(self.logits, p, reduction="none")


class OneHotCategorical(Distribution):
    """Categorical over the last axis with straight-through one-hot samples (V3: latents and discrete actor).

    ``unimix`` mixes the softmax with a uniform distribution, probs = (1 - u) softmax + u / K, so no class
    has probability below u / K (V3 Sec. 2, "unimix" 1%). ``event_ndims`` further trailing axes are summed in
    ``log_prob``/``entropy``/``kl`` (1 for the RSSM's [..., 32 latents, 32 classes]).
    """

    def __init__(self, logits: torch.Tensor, unimix: float = 0.0, event_ndims: int = 0):
        logits = logits.float()
        if unimix > 0.0:
            probs = (1.0 - unimix) * torch.softmax(logits, -1) + unimix / logits.shape[-1]
            self.log_probs = torch.log(probs)
            self.probs = probs
        else:
            self.log_probs = torch.log_softmax(logits, -1)
            self.probs = self.log_probs.exp()
        self.event_ndims = event_ndims

    @property
    def logits(self) -> torch.Tensor:
        """Normalised log-probabilities (after unimix); what the RSSM stores in its state."""
        return self.log_probs

    def _straight_through(self, index: torch.Tensor) -> torch.Tensor:
        one_hot = torch.zeros_like(self.probs).scatter(-1, index.unsqueeze(-1), 1.0)  # not in place: vmap
        return one_hot + (self.probs - self.probs.detach())  # value: exactly one-hot; gradient: d probs

    def pred(self) -> torch.Tensor:
        """Straight-through one-hot of the most likely class."""
        return self._straight_through(self.probs.argmax(-1))

    def sample(self) -> torch.Tensor:
        """Straight-through one-hot sample."""
        # Inverse CDF: the first class whose cumulative probability exceeds u ~ U[0, 1) has probability
        # p_i; one uniform per categorical instead of one Gumbel per class (about 20x faster on CPU).
        probs = self.probs.detach()
        cdf = probs.cumsum(-1)
        u = torch.rand(*probs.shape[:-1], 1, device=probs.device, dtype=probs.dtype)
        index = torch.searchsorted(cdf, u, right=True).squeeze(-1).clamp(max=probs.shape[-1] - 1)
        return self._straight_through(index)

    def log_prob(self, x: torch.Tensor) -> torch.Tensor:
        """Log-probability of one-hot ``x``."""
        return _sum_last((x.float() * self.log_probs).sum(-1), self.event_ndims)

    def entropy(self) -> torch.Tensor:
        """Entropy summed over event dims."""
        return _sum_last(-(self.probs * self.log_probs).sum(-1), self.event_ndims)

    def kl(self, other: OneHotCategorical) -> torch.Tensor:
        """KL(self || other) summed over classes and event dims."""
        return _sum_last((self.probs * (self.log_probs - other.log_probs)).sum(-1), self.event_ndims)
