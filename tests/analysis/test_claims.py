"""Claim checks: which formula reproduces a number, and saying so when none does."""

from md_bench.analysis.claims import check_claims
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
        "AVG. Score of md_h15" in text
    )
    assert "mean of md_h15's final returns over the 3 tasks (the table's rows): 800.0" in text
