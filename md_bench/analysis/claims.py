"""The paper's headline numbers, recomputed from its tables with every formula that could have produced them.

Sec. "Performance on DMC Vision Benchmarks" and the abstract claim: 90% of DreamerV3's peak in 334.7k
steps against 557.6k, a 1.67x average speedup, up to 8.8x (Pendulum Swingup), an average return of 831.1
against 780.3, +59.8% on Hopper Hop and +30.3% on Quadruped Run. The paper does not say which Mind Dreamer
horizon or which average it used, so each claim lists candidate formulas over each MD variant; a claim is
reproduced when a formula's value, rounded as printed, equals the claimed number.

`paper_findings` adds what the paper's own numbers show beyond its claims, each beside the sentence it bears
on. Quotes are verbatim, with the LaTeX rendered as plain text (the times sign as x, markup dropped) and
"[...]" marking an elision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from md_bench.analysis.labels import NAMES, task_label
from md_bench.analysis.tables import Table

__all__ = ["ClaimCheck", "Finding", "Formula", "check_claims", "format_claims", "paper_findings"]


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
                "  NOT REPRODUCED by a mean or median over all tasks of the per-task numbers; it equals "
                f"{self.printed.text} (the findings below name the subset of tasks whose means give it)"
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
    nm = thr.names
    steps = {m: thr.values(m) for m in [ref, *md]}
    n_all = len(thr.tasks)
    out: dict[str, list[Formula]] = {"md": [], "ref": [], "ratio": [], "max": []}
    ref_all = list(steps[ref].values())
    out["ref"].append(
        Formula(f"mean of {nm(ref)}'s steps over the {len(ref_all)} tasks it reaches", _mean(ref_all))
    )
    for v in md:
        mine = steps[v]
        common = [t for t in mine if t in steps[ref]]
        na = sorted(set(thr.tasks) - set(mine))
        na_text = f"; N/A on {', '.join(task_label(t) for t in na)}" if na else ""
        out["md"].append(
            Formula(
                f"mean of {nm(v)}'s steps over the {len(mine)} of {n_all} tasks it reaches "
                f"(N/A excluded{na_text})",
                _mean(list(mine.values())),
            )
        )
        if budget is not None:
            at_budget = [mine.get(t, budget) for t in thr.tasks]
            out["md"].append(
                Formula(
                    f"mean of {nm(v)}'s steps over all {n_all} tasks, N/A counted at {budget:g}k",
                    _mean(at_budget),
                )
            )
        ref_c = [steps[ref][t] for t in common]
        mine_c = [mine[t] for t in common]
        out["ref"].append(
            Formula(
                f"mean of {nm(ref)}'s steps over the {len(common)} tasks where {nm(v)} also reaches the "
                "threshold",
                _mean(ref_c),
            )
        )
        if not common:
            continue
        ratios = np.asarray(ref_c) / np.asarray(mine_c)
        out["ratio"] += [
            Formula(
                f"ratio of mean steps, mean({nm(ref)}) / mean({nm(v)}), over the {len(common)} tasks both "
                "reach",
                float(np.mean(ref_c) / np.mean(mine_c)),
            ),
            Formula(
                f"mean over the {len(common)} tasks both reach of {nm(ref)}/{nm(v)} step ratios",
                float(ratios.mean()),
            ),
            Formula(
                f"geometric mean over the {len(common)} tasks both reach of {nm(ref)}/{nm(v)} step ratios",
                float(np.exp(np.log(ratios).mean())),
            ),
            Formula(
                f"mean of {nm(ref)}'s steps over all tasks it reaches / mean of {nm(v)}'s over all it "
                "reaches",
                float(np.mean(ref_all) / np.mean(list(mine.values()))),
            ),
        ]
        best = int(ratios.argmax())
        out["max"].append(
            Formula(
                f"largest per-task ratio {nm(ref)}/{nm(v)} ({task_label(common[best])}: "
                f"{ref_c[best]:g}k / {mine_c[best]:g}k)",
                float(ratios[best]),
            )
        )
    return out


def _return_formulas(perf: Table, method: str) -> list[Formula]:
    nm = perf.names
    values = list(perf.values(method).values())
    if not values:
        return [Formula(f"mean of {nm(method)}'s per-task final returns", None)]
    return [
        Formula(
            f"mean of {nm(method)}'s final returns over the {len(values)} tasks (the table's rows)",
            float(np.mean(values)),
        ),
        Formula(
            f"median of {nm(method)}'s final returns over the {len(values)} tasks", float(np.median(values))
        ),
    ]


def _gain_formulas(perf: Table, task: str, ref: str, md: list[str]) -> list[Formula]:
    nm = perf.names
    out = []
    for v in md:
        a, b = perf.cell(task, v), perf.cell(task, ref)
        value = 100.0 * (a.value / b.value - 1.0) if a.ok and b.ok else None
        text = f"100 x ({nm(v)} / {nm(ref)} - 1) on {task_label(task)}" + (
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
    nm = perf.names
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
            "MD achieves a 1.67x average speedup over DreamerV3",
            "abstract",
            1.67,
            2,
            "x",
            tuple(speed["ratio"]),
        ),
        ClaimCheck(
            "In bottleneck tasks like Pendulum Swingup, MD accelerates convergence by an order of magnitude "
            "(>8.8x)",
            sec,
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
            Formula(f"the printed AVG. Score of {nm(first_md)}", printed[first_md])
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
            Formula(f"the printed AVG. Score of {nm(reference)}", printed[reference])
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
            "MD improves [...] Quadruped Run by +30.3%",
            f"{sec}; Table performance-comparison",
            30.3,
            1,
            "%",
            tuple(_gain_formulas(perf, "quadruped_run", reference, md)),
        ),
    ]


@dataclass(frozen=True)
class Finding:
    """What the paper's numbers show beside a sentence of the paper (quoted verbatim)."""

    quote: str
    where: str
    shows: tuple[str, ...]


def _k(value: float) -> str:
    return f"{value:.1f}k"


def _reached(table: Table, method: str) -> dict[str, float]:
    return table.values(method)


def _budget_speedups(thr90: Table, ref: str, md: list[str], budget_k: float) -> list[str]:
    out = []
    ref_steps = [thr90.cell(t, ref).value if thr90.cell(t, ref).ok else budget_k for t in thr90.tasks]
    for v in md:
        mine = [thr90.cell(t, v).value if thr90.cell(t, v).ok else budget_k for t in thr90.tasks]
        out.append(
            f"{NAMES(v)}: {np.mean(ref_steps) / np.mean(mine):.2f}x (ratio of mean steps, "
            f"{_k(float(np.mean(ref_steps)))} / {_k(float(np.mean(mine)))}), mean of the per-task ratios "
            f"{float(np.mean(np.asarray(ref_steps) / np.asarray(mine))):.2f}x"
        )
    return out


def _subset_search(perf: Table, printed: dict[str, float]) -> tuple[int, list[tuple[int, list[bool]]]]:
    """Every non-empty subset of tasks against the printed AVG row, in exact arithmetic on tenths.

    A subset matches a column when its mean, rounded half up to one decimal as the paper prints, equals
    the printed value. Returns the most columns any subset matches and those subsets (bit mask, matches).
    """
    methods = [m for m in perf.methods if m in printed]
    tenths = np.array([[round(perf.cell(t, m).value * 10) for m in methods] for t in perf.tasks], np.int64)
    target = np.array([round(printed[m] * 10) for m in methods], np.int64)
    n = len(perf.tasks)
    best, found = 0, []
    for start in range(1, 1 << n, 1 << 16):
        masks = np.arange(start, min(start + (1 << 16), 1 << n), dtype=np.int64)
        bits = (masks[:, None] >> np.arange(n)) & 1
        size = bits.sum(axis=1, keepdims=True)
        matches = (2 * (bits @ tenths) + size) // (2 * size) == target  # floor(mean + 1/2) in tenths
        count = matches.sum(axis=1)
        top = int(count.max())
        if top > best:
            best, found = top, []
        if top == best:
            found += [(int(masks[i]), matches[i].tolist()) for i in np.flatnonzero(count == best)]
    return best, found


def paper_findings(
    perf: Table, thresholds: dict[int, Table], printed: dict[str, float], budget_k: float
) -> list[Finding]:
    """What the paper's tables show that its text does not say, computed from the tables (`paper` only)."""
    ref = "dreamerv3"
    thr90 = thresholds[90]
    md = _md_variants(perf.methods)
    sec = "Sec. Performance on DMC Vision Benchmarks"
    speed_quote = (
        "On average, MD achieves 90% peak performance in 334.7k steps, delivering a 1.67x speedup over "
        "DreamerV3 (557.6k)"
    )
    out = []
    only_ref = [t for t in thr90.tasks if thr90.cell(t, ref).ok and not any(thr90.cell(t, v).ok for v in md)]
    ref_all = list(_reached(thr90, ref).values())
    entries = {(p, t, m): c.value for p, tab in thresholds.items() for (t, m), c in tab.cells.items() if c.ok}
    top = max(entries, key=entries.get)
    others_top = max(v for (_, _, m), v in entries.items() if m != "plan2explore")
    out.append(
        Finding(
            speed_quote,
            f"{sec}; Table threshold-90",
            tuple(
                f"{task_label(t)}: {NAMES(ref)} reaches 90% at {_k(thr90.cell(t, ref).value)} and every "
                f"Mind Dreamer column ({', '.join(NAMES.head(v)[1] or v for v in md)}) is N/A"
                for t in only_ref
            )
            + (
                f"334.7k and 557.6k are means over the {len(thr90.tasks) - len(only_ref)} tasks without "
                f"{', '.join(task_label(t) for t in only_ref)}; {NAMES(ref)}'s mean over all "
                f"{len(ref_all)} tasks it reaches is {_k(float(np.mean(ref_all)))}",
                f"With N/A counted at a budget of {budget_k:g}k steps, over all {len(thr90.tasks)} tasks:",
                *_budget_speedups(thr90, ref, md, budget_k),
                f"`md-bench tables paper` counts N/A at {budget_k:g}k with --na budget: every entry outside "
                f"the Plan2Explore column is below it (the largest is {_k(others_top)}); the largest entry "
                "of "
                f"all, {_k(entries[top])}, is {NAMES(top[2])}'s {top[0]}% step count on {task_label(top[1])}",
            ),
        )
    )
    p_md, p_ref = printed.get("md_h15"), printed.get(ref)
    if p_md and p_ref:
        rows = {m: float(np.mean([perf.cell(t, m).value for t in perf.tasks])) for m in ("md_h15", ref)}
        out.append(
            Finding(
                "achieving an average return of 831.1 against DreamerV3 (780.3)",
                f"{sec}; Table performance-comparison",
                (
                    f"The gain this implies, 100 x ({p_md:g} / {p_ref:g} - 1), is "
                    f"+{100 * (p_md / p_ref - 1):.2f}% on the printed AVG row; on the means of the "
                    f"{len(perf.tasks)} rows ({rows['md_h15']:.3f} / {rows[ref]:.3f}) it is "
                    f"+{100 * (rows['md_h15'] / rows[ref] - 1):.2f}%",
                ),
            )
        )
    stds = {(t, m): c.std for (t, m), c in perf.cells.items() if c.std is not None}
    zero = [(t, m) for (t, m), v in stds.items() if v == 0.0]
    per_method = {m: sum(1 for _, x in zero if x == m) for m in perf.methods}
    md_zero = sum(per_method[v] for v in md)
    out.append(
        Finding(
            "Scores are reported as Mean ± Std.",
            'caption of Table performance-comparison (the DMC figures\' captions: "over 5 random seeds")',
            (
                f"{len(zero)} of the {len(stds)} printed std cells are 0.0, {md_zero} of them in the Mind "
                "Dreamer columns ("
                + ", ".join(f"{NAMES.head(v)[1]} {per_method[v]}" for v in md)
                + ") and "
                + ", ".join(
                    f"{per_method[m]} {NAMES(m)}'s" for m in perf.methods if m not in md and per_method[m]
                )
                + "; a printed 0.0 is a std below 0.05 over the seeds' final returns",
            ),
        )
    )
    marks = sum(
        c.marker != "none"
        for tab in [perf, *thresholds.values()]
        for (_, m), c in tab.cells.items()
        if m == "plan2explore"
    )
    best = [
        (t, perf.cell(t, "plan2explore").value)
        for t in perf.tasks
        if perf.cell(t, "plan2explore").value >= max(perf.cell(t, m).value for m in perf.methods)
    ]
    out.append(
        Finding(
            "Bold indicates the best performance, and underlined indicates the second-best.",
            "caption of Table performance-comparison",
            (
                f"Plan2Explore carries {marks} marks in the five tables, yet it has the highest final return "
                "on "
                f"{len(best)} tasks: " + ", ".join(f"{task_label(t)} ({v:.1f})" for t, v in best),
            ),
        )
    )
    third = 10.0 / 3.0
    counts = {}
    for (_, _, m), v in entries.items():
        on_grid = abs(round(v / third) * third - v) <= 0.05 + 1e-9
        total, hit, above = counts.get(m, (0, 0, 0))
        counts[m] = (total + 1, hit + on_grid, above + (on_grid and v > 1000))
    p2e = counts.get("plan2explore", (0, 0, 0))
    p2e_top = max((v for (_, _, m), v in entries.items() if m == "plan2explore"), default=0.0)
    rest = [c for m, c in counts.items() if m != "plan2explore"]
    out.append(
        Finding(
            "use identical RSSM backbones and interaction budgets to ensure fairness",
            "Sec. Experimental Setup and Baselines; Tables threshold-90..75",
            (
                f"{p2e[1]} of Plan2Explore's {p2e[0]} step counts in the four threshold tables are "
                f"multiples of 10/3k (3.333k) to the printed 0.1k, {p2e[2]} of them above 1000k (up to "
                f"{_k(p2e_top)}); in the other columns {min(c[1] for c in rest)} to "
                f"{max(c[1] for c in rest)} of {min(c[0] for c in rest)} to {max(c[0] for c in rest)} are "
                f"(3 in 100 would be by chance), and none exceeds {_k(others_top)}",
            ),
        )
    )
    if printed:
        n_best, subsets = _subset_search(perf, printed)
        methods = [m for m in perf.methods if m in printed]
        lines = []
        for mask, matched in subsets[:3]:
            kept = [t for i, t in enumerate(perf.tasks) if mask >> i & 1]
            left = [t for t in perf.tasks if t not in kept]
            means = {m: float(np.mean([perf.cell(t, m).value for t in kept])) for m in methods}
            missed = [m for m, ok in zip(methods, matched, strict=True) if not ok]
            lines.append(
                f"The means over the {len(kept)} tasks without {', '.join(task_label(t) for t in left)} are "
                + ", ".join(f"{NAMES(m)} {means[m]:.6g}" for m in methods)
                + f": rounded half up, the printed AVG of {n_best} of the {len(methods)} columns; "
                + "; ".join(
                    f"{NAMES(m)} is printed as {printed[m]:g}, its mean over all {len(perf.tasks)} tasks is "
                    f"{np.mean([perf.cell(t, m).value for t in perf.tasks]):.6g}"
                    for m in missed
                )
            )
        found = (
            f"{len(subsets)} subset(s) that give all {len(methods)} printed values"
            if n_best == len(methods)
            else f"no subset that gives all {len(methods)} printed values and {len(subsets)} that give "
            f"{n_best}"
        )
        lines.append(
            f"An exhaustive search over all {2 ** len(perf.tasks) - 1} non-empty subsets of the "
            f"{len(perf.tasks)} tasks finds {found}"
        )
        out.append(Finding("AVG. Score", "Table performance-comparison, its last row", tuple(lines)))
    return out


def format_claims(checks: list[ClaimCheck], findings: list[Finding] | None = None) -> str:
    """All claims as text, with a count of those reproduced, then the findings (if any)."""
    lines = ["Headline claims recomputed"]
    for i, check in enumerate(checks, 1):
        body = check.lines()
        lines += [f"{i}. {body[0]}"] + body[1:]
    n = sum(c.match is not None for c in checks)
    lines.append(f"{n} of {len(checks)} claims reproduced by a formula from the per-task numbers.")
    if findings:
        lines += ["", "What the paper's numbers also show"]
        for i, f in enumerate(findings, 1):
            lines.append(f'{i}. "{f.quote}" ({f.where}):')
            lines += [f"  - {line}" for line in f.shows]
    return "\n".join(lines) + "\n"
