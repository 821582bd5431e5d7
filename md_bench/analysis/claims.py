"""The paper's headline numbers, recomputed from its tables with every formula that could have produced them.

Sec. "Performance on DMC Vision Benchmarks" and the abstract claim: 90% of DreamerV3's peak in 334.7k
steps against 557.6k, a 1.67x average speedup, up to 8.8x (Pendulum Swingup), an average return of 831.1
against 780.3, +59.8% on Hopper Hop and +30.3% on Quadruped Run. The paper does not say which Mind Dreamer
horizon or which average it used, so each claim lists candidate formulas over each MD variant; a claim is
reproduced when a formula's value, rounded as printed, equals the claimed number.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from md_bench.analysis.tables import Table

__all__ = ["ClaimCheck", "Formula", "check_claims", "format_claims"]


@dataclass(frozen=True)
class Formula:
    """A way to compute a claimed number, and its value (None where the source lacks the data)."""

    text: str
    value: float | None


@dataclass(frozen=True)
class ClaimCheck:
    """One claim, the formulas tried in order, and the number as printed in a table row if there is one."""

    quote: str
    where: str
    claimed: float
    decimals: int
    unit: str
    formulas: tuple[Formula, ...]
    printed: Formula | None = None

    def _matches(self, f: Formula | None) -> bool:
        return f is not None and f.value is not None and round(f.value, self.decimals) == self.claimed

    @property
    def match(self) -> Formula | None:
        """The first formula that reproduces the claim."""
        return next((f for f in self.formulas if self._matches(f)), None)

    def lines(self) -> list[str]:
        """The claim, the value recomputed, the formula used and whether it matches."""

        def show(v: float | None) -> str:
            return (
                "n/a (missing data)" if v is None else f"{v:.{self.decimals}f}{self.unit} (unrounded {v:.6g})"
            )

        out = [f'"{self.quote}" ({self.where}): claimed {self.claimed:.{self.decimals}f}{self.unit}']
        hit = self.match
        if hit is not None:
            out += [f"  recomputed {show(hit.value)}: MATCHES", f"  formula: {hit.text}"]
            return out
        if self._matches(self.printed):
            out.append(
                f"  NOT REPRODUCED by any formula from the per-task numbers; it equals {self.printed.text}"
            )
        else:
            out.append("  NOT REPRODUCED by any formula tried:")
        out += [f"  - {f.text}: {show(f.value)}" for f in self.formulas]
        return out


def _md_variants(methods: list[str]) -> list[str]:
    """MD variants, the 15-step horizon first (the paper's best column), then the others."""
    md = [m for m in methods if m.startswith("md")]
    return sorted(md, key=lambda m: (m != "md_h15", m))


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def _speed_formulas(thr: Table, ref: str, md: list[str], budget: float | None) -> dict[str, list[Formula]]:
    steps = {m: thr.values(m) for m in [ref, *md]}
    n_all = len(thr.tasks)
    out: dict[str, list[Formula]] = {"md": [], "ref": [], "ratio": [], "max": []}
    ref_all = list(steps[ref].values())
    out["ref"].append(
        Formula(f"mean of {ref}'s steps over the {len(ref_all)} tasks it reaches", _mean(ref_all))
    )
    for v in md:
        mine = steps[v]
        common = [t for t in mine if t in steps[ref]]
        na = sorted(set(thr.tasks) - set(mine))
        na_text = f"; N/A on {', '.join(na)}" if na else ""
        out["md"].append(
            Formula(
                f"mean of {v}'s steps over the {len(mine)} of {n_all} tasks it reaches "
                f"(N/A excluded{na_text})",
                _mean(list(mine.values())),
            )
        )
        if budget is not None:
            at_budget = [mine.get(t, budget) for t in thr.tasks]
            out["md"].append(
                Formula(
                    f"mean of {v}'s steps over all {n_all} tasks, N/A counted at {budget:g}k",
                    _mean(at_budget),
                )
            )
        ref_c = [steps[ref][t] for t in common]
        mine_c = [mine[t] for t in common]
        out["ref"].append(
            Formula(
                f"mean of {ref}'s steps over the {len(common)} tasks where {v} also reaches the threshold",
                _mean(ref_c),
            )
        )
        if not common:
            continue
        ratios = np.asarray(ref_c) / np.asarray(mine_c)
        out["ratio"] += [
            Formula(
                f"ratio of mean steps, mean({ref}) / mean({v}), over the {len(common)} tasks both reach",
                float(np.mean(ref_c) / np.mean(mine_c)),
            ),
            Formula(
                f"mean over the {len(common)} tasks both reach of {ref}/{v} step ratios", float(ratios.mean())
            ),
            Formula(
                f"geometric mean over the {len(common)} tasks both reach of {ref}/{v} step ratios",
                float(np.exp(np.log(ratios).mean())),
            ),
            Formula(
                f"mean of {ref}'s steps over all tasks it reaches / mean of {v}'s over all it reaches",
                float(np.mean(ref_all) / np.mean(list(mine.values()))),
            ),
        ]
        best = int(ratios.argmax())
        out["max"].append(
            Formula(
                f"largest per-task ratio {ref}/{v} ({common[best]}: {ref_c[best]:g}k / {mine_c[best]:g}k)",
                float(ratios[best]),
            )
        )
    return out


def _return_formulas(perf: Table, method: str) -> list[Formula]:
    values = list(perf.values(method).values())
    if not values:
        return [Formula(f"mean of {method}'s per-task final returns", None)]
    return [
        Formula(
            f"mean of {method}'s final returns over the {len(values)} tasks (the table's rows)",
            float(np.mean(values)),
        ),
        Formula(f"median of {method}'s final returns over the {len(values)} tasks", float(np.median(values))),
    ]


def _gain_formulas(perf: Table, task: str, ref: str, md: list[str]) -> list[Formula]:
    out = []
    for v in md:
        a, b = perf.cell(task, v), perf.cell(task, ref)
        value = 100.0 * (a.value / b.value - 1.0) if a.ok and b.ok else None
        text = f"100 x ({v} / {ref} - 1) on {task}" + (
            f" ({a.value:g} / {b.value:g})" if value is not None else ""
        )
        out.append(Formula(text, value))
    return out


def check_claims(
    perf: Table,
    thr90: Table,
    reference: str = "dreamerv3",
    budget_k: float | None = None,
    printed_avg: dict[str, float] | None = None,
) -> list[ClaimCheck]:
    """Recompute the paper's eight headline numbers from a performance table and a 90% threshold table."""
    md = _md_variants(perf.methods)
    speed = (
        _speed_formulas(thr90, reference, md, budget_k)
        if reference in thr90.methods
        else {"md": [], "ref": [], "ratio": [], "max": []}
    )
    printed = printed_avg or {}
    md_return = [f for v in md for f in _return_formulas(perf, v)]
    first_md = md[0] if md else "md_h15"
    sec = "Sec. Performance on DMC Vision Benchmarks"
    return [
        ClaimCheck(
            "On average, MD achieves 90% peak performance in 334.7k steps",
            f"{sec}; Table threshold-90",
            334.7,
            1,
            "k",
            tuple(speed["md"]),
        ),
        ClaimCheck(
            "delivering a 1.67x speedup over DreamerV3 (557.6k)",
            f"{sec}; Table threshold-90",
            557.6,
            1,
            "k",
            tuple(speed["ref"]),
        ),
        ClaimCheck(
            "1.67x average speedup over DreamerV3", "abstract; " + sec, 1.67, 2, "x", tuple(speed["ratio"])
        ),
        ClaimCheck(
            "acceleration reaching up to 8.8x (>8.8x on Pendulum Swingup)",
            "abstract; " + sec,
            8.8,
            1,
            "x",
            tuple(speed["max"]),
        ),
        ClaimCheck(
            "an average return of 831.1",
            f"{sec}; Table performance-comparison",
            831.1,
            1,
            "",
            tuple(md_return),
            Formula(f"the printed AVG. Score of {first_md}", printed[first_md])
            if first_md in printed
            else None,
        ),
        ClaimCheck(
            "against DreamerV3 (780.3)",
            f"{sec}; Table performance-comparison",
            780.3,
            1,
            "",
            tuple(_return_formulas(perf, reference)),
            Formula(f"the printed AVG. Score of {reference}", printed[reference])
            if reference in printed
            else None,
        ),
        ClaimCheck(
            "MD improves Hopper Hop by +59.8%",
            f"{sec}; Table performance-comparison",
            59.8,
            1,
            "%",
            tuple(_gain_formulas(perf, "hopper_hop", reference, md)),
        ),
        ClaimCheck(
            "MD improves Quadruped Run by +30.3%",
            f"{sec}; Table performance-comparison",
            30.3,
            1,
            "%",
            tuple(_gain_formulas(perf, "quadruped_run", reference, md)),
        ),
    ]


def format_claims(checks: list[ClaimCheck]) -> str:
    """All claims as text, with a count of those reproduced."""
    lines = ["Headline claims recomputed"]
    for i, check in enumerate(checks, 1):
        body = check.lines()
        lines += [f"{i}. {body[0]}"] + body[1:]
    n = sum(c.match is not None for c in checks)
    lines.append(f"{n} of {len(checks)} claims reproduced by a formula from the per-task numbers.")
    return "\n".join(lines) + "\n"
