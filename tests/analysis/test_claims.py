"""Claim checks: which formula reproduces a number, and saying so when none does."""

import re

from md_bench.analysis.claims import _subset_search, check_claims, paper_findings
from md_bench.analysis.paper import PAPER_BUDGET_K, load_paper_tables
from md_bench.analysis.tables import Cell, Table

TASKS = ["hopper_hop", "pendulum_swingup", "quadruped_run"]


def table(key, values, better):
    cells = {(t, m): (Cell(v) if v is not None else Cell(status="na")) for (t, m), v in values.items()}
    return Table(key=key, title=key, tasks=TASKS, methods=["dreamerv3", "md_h15"], cells=cells, better=better)


def test_claims_pick_the_formula_that_reproduces_each_number():
    # md_h15 steps 100, 200, N/A; dreamerv3 400, 400, 500 -> per-task ratios 4 and 2.
    thr = table(
        "threshold_90",
        {
            ("hopper_hop", "dreamerv3"): 400.0,
            ("hopper_hop", "md_h15"): 100.0,
            ("pendulum_swingup", "dreamerv3"): 400.0,
            ("pendulum_swingup", "md_h15"): 200.0,
            ("quadruped_run", "dreamerv3"): 500.0,
            ("quadruped_run", "md_h15"): None,
        },
        "lower",
    )
    perf = table(
        "performance",
        {
            ("hopper_hop", "dreamerv3"): 100.0,
            ("hopper_hop", "md_h15"): 159.8,
            ("pendulum_swingup", "dreamerv3"): 100.0,
            ("pendulum_swingup", "md_h15"): 100.0,
            ("quadruped_run", "dreamerv3"): 100.0,
            ("quadruped_run", "md_h15"): 130.3,
        },
        "higher",
    )
    checks = check_claims(perf, thr)
    values = {c.claimed: (c.match.value if c.match else None) for c in checks}
    # None of the paper's step numbers can come from these tables...
    assert values[334.7] is None and values[557.6] is None and values[1.67] is None and values[8.8] is None
    # ...but the two percentages do: 159.8 / 100 - 1 and 130.3 / 100 - 1.
    assert round(values[59.8], 1) == 59.8 and round(values[30.3], 1) == 30.3
    speed = next(c for c in checks if c.claimed == 1.67)
    tried = {f.text.split(",")[0].split(" over")[0]: f.value for f in speed.formulas}
    assert (
        tried["ratio of mean steps"] == 400 / 150
    )  # over the 2 tasks both reach: mean(400, 400) / mean(100, 200)
    assert tried["mean"] == 3.0  # mean of ratios (4 + 2) / 2
    assert "NOT REPRODUCED by any formula tried:" in "\n".join(speed.lines())
    avg = next(c for c in checks if c.claimed == 831.1)
    assert "NOT REPRODUCED" in "\n".join(avg.lines())


def test_a_number_only_in_the_printed_row_is_reported_as_such():
    perf = table("performance", {(t, m): 800.0 for t in TASKS for m in ("dreamerv3", "md_h15")}, "higher")
    thr = table("threshold_90", {(t, m): 100.0 for t in TASKS for m in ("dreamerv3", "md_h15")}, "lower")
    checks = check_claims(perf, thr, printed_avg={"md_h15": 831.1, "dreamerv3": 780.3})
    text = "\n".join(next(c for c in checks if c.claimed == 831.1).lines())
    assert (
        "NOT REPRODUCED by a mean or median over all tasks of the per-task numbers; it equals the printed "
        "AVG. Score of Mind Dreamer 15 Horizon" in text
    )
    assert "mean of Mind Dreamer 15 Horizon's final returns over the 3 tasks (the table's rows): 800.0" in (
        text
    )


def _plain(tex: str) -> str:
    """The paper's LaTeX as the claims quote it: symbols as text, markup dropped, whitespace collapsed."""
    for a, b in (("$\\times$", "x"), ("\\times", "x"), ("$>$", ">"), ("$\\pm$", "±"), ("\\%", "%")):
        tex = tex.replace(a, b)
    for _ in range(3):
        tex = re.sub(r"\\(?:textbf|textit|underline)\{([^{}]*)\}", r"\1", tex)
    return re.sub(r"\s+", " ", tex)


def test_every_quote_is_verbatim_in_the_paper(paper_tex):
    paper = load_paper_tables()
    printed = {m: c.value for m, c in paper.performance.summary[0][1].items()}
    quotes = [c.quote for c in check_claims(paper.performance, paper.thresholds[90], printed_avg=printed)]
    quotes += [f.quote for f in paper_findings(paper.performance, paper.thresholds, printed, PAPER_BUDGET_K)]
    text = _plain(paper_tex)
    for quote in quotes:
        pos = 0
        for part in quote.split(" [...] "):  # an elision: the parts appear in this order
            found = text.find(part, pos)
            assert found >= 0, part
            pos = found + len(part)


def test_findings_on_the_papers_numbers():
    # Every number below was computed by hand from results/paper/*.csv (a separate script summing the
    # decimal strings): see the comments.
    paper = load_paper_tables()
    printed = {m: c.value for m, c in paper.performance.summary[0][1].items()}
    text = "\n".join(
        line
        for f in paper_findings(paper.performance, paper.thresholds, printed, PAPER_BUDGET_K)
        for line in f.shows
    )
    # Reacher Hard 90%: dreamerv3 767.2, md_h10/h15/h5 N/A.
    assert "Reacher Hard: Dreamer V3 reaches 90% at 767.2k and every Mind Dreamer column" in text
    # N/A at 1000k: dreamerv3's 20 entries sum to 11361.4 (mean 568.07); md_h15's 19 sum to 6359.1, plus
    # 1000 -> 7359.1 / 20 = 367.955; 568.07 / 367.955 = 1.5439.
    assert "Mind Dreamer 15 Horizon: 1.54x (ratio of mean steps, 568.1k / 368.0k)" in text
    assert "the largest entry of all, 3256.7k, is Plan2Explore's 80% step count on Acrobot Swingup" in text
    # 831.1 / 780.3 = 1.0651; 864.785 / 825.865 = 1.0471.
    assert "is +6.51% on the printed AVG row" in text and "(864.785 / 825.865) it is +4.71%" in text
    # std 0.0: md_h10 17, md_h15 14, md_h5 15, dreamerv3 2 (of 6 x 20 = 120 cells).
    assert "48 of the 120 printed std cells are 0.0, 46 of them in the Mind Dreamer columns" in text
    assert "(15 Horizon 14, 10 Horizon 17, 5 Horizon 15) and 2 Dreamer V3's" in text
    assert (
        "Plan2Explore carries 0 marks in the five tables, yet it has the highest final return on 3 tasks: "
        in text
    )
    assert "Finger Spin (901.3), Quadruped Walk (958.3), Reacher Hard (954.9)" in text
    # e.g. 2110.0 = 633 x 10/3, 3256.7 ~ 977 x 10/3 (3256.67); 12 + 12 + 15 + 15 reached entries.
    assert "54 of Plan2Explore's 54 step counts in the four threshold tables are multiples of 10/3k" in text
    assert "28 of them above 1000k (up to 3256.7k)" in text and "none exceeds 985.4k" in text
    # Leaving out the four cartpole tasks, Cup Catch and Walker Stand: md_h15 sums to 11634.7 / 14 = 831.05,
    # dreamerv3 10924.2 / 14 = 780.3; Plan2Explore 9554.6 / 14 = 682.47 but 720.725 over all 20.
    assert (
        "The means over the 14 tasks without Cartpole Balance, Cartpole Balance Sparse, Cartpole Swingup, "
        "Cartpole Swingup Sparse, Cup Catch, Walker Stand are Dreamer V2 668.264, Dreamer V3 780.3, Mind "
        "Dreamer 10 Horizon 820.529, Mind Dreamer 15 Horizon 831.05, Mind Dreamer 5 Horizon 801.157, "
        "Plan2Explore 682.471: rounded half up, the printed AVG of 5 of the 6 columns; Plan2Explore is "
        "printed as 720.7, its mean over all 20 tasks is 720.725" in text
    )
    assert "finds no subset that gives all 6 printed values and 1 that give 5" in text


def test_subset_search_rounds_half_up_in_exact_arithmetic():
    # Values 0.1 and 0.2: their mean 0.15 is printed 0.2 (half up), which floats could round down.
    perf = table(
        "performance",
        {("hopper_hop", m): v for m, v in (("dreamerv3", 0.1), ("md_h15", 0.2))}
        | {("pendulum_swingup", m): 0.2 for m in ("dreamerv3", "md_h15")}
        | {("quadruped_run", m): 9.0 for m in ("dreamerv3", "md_h15")},
        "higher",
    )
    best, subsets = _subset_search(perf, {"dreamerv3": 0.2, "md_h15": 0.2})
    # dreamerv3 needs {pendulum} (0.2) or {hopper, pendulum} (0.15 -> 0.2); md_h15 any non-empty subset of
    # the first two tasks: both match on masks 0b010 and 0b011.
    assert best == 2 and [m for m, _ in subsets] == [0b010, 0b011]
