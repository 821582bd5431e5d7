"""The ladder table from hand-made evaluation logs: reaches, paired ratios, censoring, return area."""

import json

import pandas as pd
import pytest

from md_bench.study.ladder import (
    SECONDARY_COMPARISONS,
    headline_markdown,
    holm_families,
    ladder_markdown,
    ladder_rows,
    ladder_tables,
    per_seed_markdown,
    point_of,
    secondary_markdown,
    verdict,
    without_note,
)
from md_bench.study.paired import Time, compare
from md_bench.study.precondition_summary import precondition_line
from md_bench.study.rundata import RunData

BUDGET, EPISODES = 8000, 4
COMPARISON = {c.arm: c for c in SECONDARY_COMPARISONS}


def _run(tmp_path, algo, seed, reach_from, ret):
    """A done run whose evaluations (every 1k) reach ring 2 in every episode from ``reach_from`` on."""
    path = tmp_path / algo / f"seed_{seed}"
    path.mkdir(parents=True)
    rows = []
    for step in range(1000, BUDGET + 1, 1000):
        for k in range(EPISODES):
            hit = reach_from is not None and step >= reach_from
            rows.append({"step": step, "episode": k, "return": ret, "length": 500,
                         "ring_max": 2 if hit else 1, "ring2_step": 100 if hit else -1, "ring3_step": -1})
    (path / "eval_episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    episodes = pd.DataFrame({"step": [500, 1000, 1500], "length": [500] * 3, "return": [50.0] * 3,
                             "ring_max": [1, 1, 2], "ring2_step": [-1, -1, 200], "ring3_step": [-1] * 3})
    return RunData(algo, seed, path, "done", BUDGET, BUDGET, episodes, pd.DataFrame(), ())


def test_reaches_ratios_and_censoring_by_hand(tmp_path):
    runs = [_run(tmp_path, "dreamerv3", 0, 4000, 50.0), _run(tmp_path, "dreamerv3", 1, 6000, 50.0),
            _run(tmp_path, "dreamerv3", 2, None, 50.0), _run(tmp_path, "arm", 0, 2000, 100.0),
            _run(tmp_path, "arm", 1, 3000, 100.0), _run(tmp_path, "arm", 2, 4000, 100.0)]
    per_run, table = ladder_tables(runs, prefill=1000, budget=BUDGET, n_boot=500)
    reach = per_run.set_index(["algo", "seed"])
    assert reach.loc[("dreamerv3", 0), "reach2"] == 4000
    assert not reach.loc[("dreamerv3", 0), "reach2_censored"]
    assert reach.loc[("dreamerv3", 2), "reach2"] == BUDGET and reach.loc[("dreamerv3", 2), "reach2_censored"]
    # every evaluation passes from ``reach_from`` on, so the held reach (3 in a row) is the same step:
    # 6k starts 6k, 7k, 8k; the run that never passes is censored for both
    assert reach.loc[("dreamerv3", 1), "held2"] == 6000 and not reach.loc[("dreamerv3", 1), "held2_censored"]
    assert reach.loc[("dreamerv3", 2), "held2_censored"]
    assert reach.loc[("arm", 1), "auc"] == 100.0
    # first hits after the 1,000-step prefill: the third episode hits ring 2 at step 1000 + 200
    assert reach.loc[("arm", 0), "hit2_post"] == 200 and not reach.loc[("arm", 0), "hit2_censored"]
    row = table[(table["metric"] == "reach2") & (table["arm"] == "arm")].iloc[0]
    # per-seed ratios 4000/2000, 6000/3000 and >= 8000/4000: the median is exactly 2 whatever the bound
    assert row["median_ratio"].startswith("2.00x") and row["pairs"] == "3"
    assert row["censored"] == "ref 1, arm 0 (both 0)"
    held = table[(table["metric"] == "held2") & (table["arm"] == "arm")].iloc[0]
    assert held["median_ratio"].startswith("2.00x") and held["censored"] == "ref 1, arm 0 (both 0)"
    # one arm: Holm's p is the Wilcoxon p (exact, 3 pairs: 0.250), too few pairs for a verdict
    assert row["holm_p"] == "0.250" and row["verdict"] == "no detectable difference at 3 pairs"
    assert held["holm_p"] == "-" and held["verdict"] == "-"  # secondary: no verdict
    ring3 = table[(table["metric"] == "reach3") & (table["arm"] == "arm")].iloc[0]
    assert ring3["censored"] == "ref 3, arm 3 (both 3)" and ring3["median_ratio"].startswith("1.00x")
    auc = table[table["metric"] == "auc"].iloc[0]
    assert auc["median_ratio"].startswith("+50.0 [+50.0, +50.0]")
    text = "\n".join(ladder_markdown(per_run, table, "dreamerv3", BUDGET, 1000))
    assert "### held reach, ring 2 (secondary: 3 passing evaluations in a row)" in text
    assert "### reliable reach, ring 2" in text and "| arm | 3 | ref 1, arm 0 (both 0) | 2.00x" in text
    # the per-seed table: reference first, censored reaches as "> budget", a missing run as "-"
    assert "| seed | `dreamerv3` | `arm` |" in text
    assert "| 0 | 4k / > 8k; held 4k / > 8k; area 50.0 | 2k / > 8k; held 2k / > 8k; area 100.0 |" in text
    assert "| 2 | > 8k / > 8k; held > 8k / > 8k; area 50.0 | 4k / > 8k; held 4k / > 8k; area 100.0 |" in text
    partial = per_run[~((per_run["algo"] == "arm") & (per_run["seed"] == 2))]
    assert "| 2 | > 8k / > 8k; held > 8k / > 8k; area 50.0 | - |" in per_seed_markdown(partial, "dreamerv3")


def test_runs_without_evaluation_episodes_give_no_ladder(tmp_path):
    run = _run(tmp_path, "dreamerv3", 0, 4000, 50.0)
    (run.path / "eval_episodes.jsonl").unlink()
    per_run, table = ladder_tables([run], prefill=1000, budget=BUDGET)
    assert per_run.empty and table.empty
    assert ladder_markdown(per_run, table, "dreamerv3", BUDGET, 1000) == []


def test_the_verdict_needs_holm_under_alpha_and_a_median_its_bounds_cannot_move_across_one():
    six = range(6)  # 6 pairs, all one sign: the exact two-sided Wilcoxon p is 2 / 2**6 = 0.03125
    faster = compare({s: Time(20000.0) for s in six}, {s: Time(10000.0) for s in six}, 30000.0, n_boot=100)
    assert faster.wilcoxon_p == 0.03125
    assert verdict(faster, faster.wilcoxon_p) == "arm faster"
    assert verdict(faster, 0.0625) == "no detectable difference at 6 pairs"  # Holm over two such arms
    bound = compare({s: Time(30000.0, True) for s in six}, {s: Time(10000.0) for s in six}, 30000.0,
                    n_boot=100)  # the reference never got there: >= 3x on every pair, still faster
    assert verdict(bound, bound.wilcoxon_p) == "arm faster"
    slower = compare({s: Time(10000.0) for s in six}, {s: Time(30000.0, True) for s in six}, 30000.0,
                     n_boot=100)
    assert verdict(slower, slower.wilcoxon_p) == "arm slower"
    # a median the bounds can move either way: 3 pairs >= 2x (reference censored), 3 pairs <= 1/2x
    mixed = compare({s: Time(30000.0, True) if s < 3 else Time(10000.0) for s in six},
                    {s: Time(15000.0) if s < 3 else Time(20000.0, True) for s in six}, 30000.0, n_boot=100)
    assert mixed.median_ratio.value.side == "both"
    assert verdict(mixed, 0.01).startswith("undetermined")


def test_arms_against_the_oracle_arm_are_a_secondary_table_without_verdicts(tmp_path):
    runs = [_run(tmp_path, "dreamerv3_oracle", s, 2000, 200.0) for s in range(3)]
    runs += [_run(tmp_path, "md", 0, 4000, 150.0), _run(tmp_path, "md", 1, 6000, 150.0),
             _run(tmp_path, "md", 2, None, 100.0)]
    per_run, _ = ladder_tables(runs, prefill=1000, budget=BUDGET, reference="dreamerv3_oracle", n_boot=200)
    table = ladder_rows(per_run, 1000, BUDGET, "dreamerv3_oracle", n_boot=200, verdicts=False)
    reach2 = table[(table["metric"] == "reach2") & (table["arm"] == "md")].iloc[0]
    # 2000/4000, 2000/6000, 2000/>= 8000: the median is 1/3x, and the censored arm can only push it lower
    assert reach2["median_ratio"].startswith("0.33x") and reach2["censored"] == "ref 0, arm 1 (both 0)"
    assert set(table["holm_p"]) == {"-"} and set(table["verdict"]) == {"-"}
    text = "\n".join(secondary_markdown(table, COMPARISON["dreamerv3_oracle"]))
    assert "## Against oracle starts (`dreamerv3_oracle`, the upper bound; secondary)" in text
    # area: md - oracle = -50, -50, -100 (mean -66.7)
    assert "| md | 3 | 0.33x [" in text and "| -66.7 [" in text
    assert secondary_markdown(table.iloc[0:0], COMPARISON["dreamerv3_oracle"]) == []


def test_arms_against_coverage_starts_tell_targeting_from_coverage(tmp_path):
    runs = [_run(tmp_path, "dreamerv3_coverage", s, 4000, 100.0) for s in range(3)]
    runs += [_run(tmp_path, "dreamerv3_oracle", s, 2000, 200.0) for s in range(3)]
    runs += [_run(tmp_path, "md", s, 8000 if s else 4000, 100.0) for s in range(3)]
    per_run, _ = ladder_tables(runs, prefill=1000, budget=BUDGET, reference="dreamerv3_coverage", n_boot=200)
    table = ladder_rows(per_run, 1000, BUDGET, "dreamerv3_coverage", n_boot=200, verdicts=False)
    reach2 = table[table["metric"] == "reach2"].set_index("arm")
    # oracle: 4000/2000 on every seed; md: 4000/4000, 4000/8000, 4000/8000 -> median 1/2x
    assert reach2.loc["dreamerv3_oracle", "median_ratio"].startswith("2.00x")
    assert reach2.loc["md", "median_ratio"].startswith("0.50x")
    text = "\n".join(secondary_markdown(table, COMPARISON["dreamerv3_coverage"]))
    assert "## Against coverage starts (`dreamerv3_coverage`, coverage without targeting; secondary)" in text
    assert "targeting adds to coverage" in text and "return area, arm - dreamerv3_coverage" in text
    assert "| dreamerv3_oracle | 3 | 2.00x [" in text and "| +100.0 [+100.0, +100.0] |" in text
    assert secondary_markdown(table.iloc[0:0], COMPARISON["dreamerv3_coverage"]) == []


@pytest.mark.parametrize(("other", "reach", "area", "ratio", "mean", "title", "reading"), [
    # md against the identity arm's 4k: ratios 2, 1, 1/2 -> 1x; areas +50, 0, -50 -> +0.0
    ("md_identity_g", (2000, 4000, 8000), (150.0, 100.0, 50.0), "1.00x", "+0.0",
     "an identity generator (`md_identity_g`, re-drawn z at MD's scored starts; secondary)",
     "the learned jump adds to MD's scoring"),
    # md against the placebo's 4k: ratios 2, 2, 1 -> 2x; areas +50, +50, 0 -> +33.3
    ("md_no_gen", (2000, 2000, 4000), (150.0, 150.0, 100.0), "2.00x", "+33.3",
     "the placebo (`md_no_gen`, MD's learners, no generated starts; secondary)", "more than luck"),
])
def test_arms_against_an_md_reference_tell_its_part_of_the_gain(tmp_path, other, reach, area, ratio, mean,
                                                                 title, reading):
    runs = [_run(tmp_path, other, s, 4000, 100.0) for s in range(3)]
    runs += [_run(tmp_path, "md", s, reach[s], area[s]) for s in range(3)]
    per_run, _ = ladder_tables(runs, prefill=1000, budget=BUDGET, reference=other, n_boot=200)
    table = ladder_rows(per_run, 1000, BUDGET, other, n_boot=200, verdicts=False)
    reach2 = table[(table["metric"] == "reach2") & (table["arm"] == "md")].iloc[0]
    assert reach2["median_ratio"].startswith(ratio)
    assert set(table["verdict"]) == set(table["holm_p"]) == {"-"}  # secondary: no correction, no verdict
    text = "\n".join(secondary_markdown(table, COMPARISON[other]))
    assert f"## Against {title}" in text and reading in text and f"return area, arm - {other}" in text
    assert f"| md | 3 | {ratio} [" in text and f"| {mean} [" in text
    assert secondary_markdown(table.iloc[0:0], COMPARISON[other]) == []


def test_cell_parts():
    assert without_note("0.0625 (exact, 5 pairs)") == "0.0625"
    assert without_note("+83.2 [+23.0, +168.0] (mean difference)") == "+83.2 [+23.0, +168.0]"
    assert point_of("+83.2 [+23.0, +168.0] (mean difference)") == "+83.2"
    assert point_of("≥ 1.25x [1.00x, ≥ 2.00x]") == "≥ 1.25x"
    assert point_of("0.25 (exact, 4 pairs)") == "0.25" and point_of("-") == "-"


def test_the_headline_puts_each_arms_primary_verdicts_and_secondary_readings_in_one_row(tmp_path):
    runs = [_run(tmp_path, "dreamerv3", 0, 4000, 50.0), _run(tmp_path, "dreamerv3", 1, 6000, 50.0),
            _run(tmp_path, "dreamerv3", 2, None, 50.0), _run(tmp_path, "arm", 0, 2000, 100.0),
            _run(tmp_path, "arm", 1, 3000, 100.0), _run(tmp_path, "arm", 2, 4000, 100.0)]
    _, table = ladder_tables(runs, prefill=1000, budget=BUDGET, n_boot=500)
    lines = headline_markdown([("hard", table), ("easy", table.iloc[0:0])], "dreamerv3")
    assert lines[0].startswith("| difficulty | arm | pairs | reliable reach ring 2: t_dreamerv3 / t_arm")
    rows = [line for line in lines if line.startswith("| hard")]
    assert len(rows) == 1 and lines[-1] == ""  # the level without a ladder gives no row
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    reach2 = table[(table["metric"] == "reach2")].iloc[0]
    # ring 2: ratio 2.00x (see above), Holm p 0.250, no verdict at 3 pairs; ring 3 never reached: 1.00x
    no_verdict = "no detectable difference at 3 pairs"
    assert cells[:6] == ["hard", "arm", "3", reach2["median_ratio"], "0.250", no_verdict]
    assert cells[6].startswith("1.00x") and cells[8] == no_verdict
    assert cells[9].startswith("2.00x / 1.00x, p 0.250 / ")  # held reach: points and Wilcoxon p
    assert cells[10] == "+50.0 [+50.0, +50.0]"  # the area difference without its note
    assert headline_markdown([("hard", table.iloc[0:0])], "dreamerv3") == []


def test_the_precondition_line_counts_passes_and_names_failures():
    items = [("dreamerv3/seed_0", {"passed": True}), ("md/seed_1", {"passed": False}),
             ("md/seed_2", {"passed": True})]
    assert precondition_line(items) == ("Precondition at each run's final checkpoint: 2 of 3 runs pass every "
                                        "check; failing: md/seed_1.")
    assert precondition_line(items[:1]).endswith("1 of 1 runs pass every check.")
    assert precondition_line([]) == ""


def test_a_result_at_fewer_pairs_than_the_budget_plans_is_marked_as_an_interim_look():
    from md_bench.study.report import _headline_intro
    from md_bench.study.three_ring import BUDGETS

    mech = BUDGETS["mech"]  # plans 10 seeds, i.e. 10 pairs per arm
    six = pd.DataFrame({"arm": ["md", "md_literal"], "pairs": ["6", "6"]})
    text = " ".join(_headline_intro(mech, [six]))
    assert "**Interim look: 6 of the 10 planned pairs**" in text and "read once, at 10 pairs" in text
    ten = pd.DataFrame({"arm": ["md", "md_literal"], "pairs": ["10", "10"]})
    assert "Interim" not in " ".join(_headline_intro(mech, [ten]))
    # an arm that joined later is an interim look of its own, named, while the others are read in full
    later = pd.DataFrame({"arm": ["md", "md", "dreamerv3_coverage"], "pairs": ["10", "10", "8"]})
    text = " ".join(_headline_intro(mech, [later]))
    assert "**Interim look for `dreamerv3_coverage` (8 of the 10 planned pairs)**" in text
    assert "`md`" not in text
    # an arm's fewest pairs over the levels decide
    assert "Interim look for `md_literal` (6 of" in " ".join(_headline_intro(mech, [ten, six.iloc[1:]]))


def _holm_row(table, arm):
    return table[(table["metric"] == "reach2") & (table["arm"] == arm)].iloc[0]


def test_holm_runs_within_declared_families_counting_arms_not_yet_run(tmp_path):
    """6 pairs all 2x faster: Wilcoxon p 2 / 2**6 = 0.03125 each; Holm's m is the family's declared size."""
    runs = [_run(tmp_path, "dreamerv3", s, 6000, 50.0) for s in range(6)]
    for arm in ("dreamerv3_oracle", "md", "dreamerv3_coverage", "md_no_gen", "mine"):
        runs += [_run(tmp_path, arm, s, 3000, 100.0) for s in range(6)]
    per_run, table = ladder_tables(runs, prefill=1000, budget=BUDGET, n_boot=200)
    oracle, md, coverage, placebo, mine = (_holm_row(table, a) for a in ("dreamerv3_oracle", "md",
                                                                          "dreamerv3_coverage", "md_no_gen",
                                                                          "mine"))
    assert oracle["wilcoxon_p"].startswith("0.031") and coverage["wilcoxon_p"].startswith("0.031")
    # the first family counts md_literal (not run) as p = 1: 3 x 0.03125, then max(., 2 x 0.03125)
    assert oracle["holm_p"] == md["holm_p"] == "0.094"
    assert oracle["holm_family"] == "3 arms: dreamerv3_oracle, md, md_literal"
    assert oracle["verdict"] == "no detectable difference at 6 pairs"
    # the later family counts its 3 arms not yet run: 4 x 0.03125; the oracle family's p does not move
    assert coverage["holm_p"] == "0.125"
    assert coverage["holm_family"] == "4 arms: dreamerv3_coverage, md_identity_g, md_online_psi, md_guarded"
    # the placebo is a declared family of one: uncorrected, and it moves no other family's p
    assert placebo["holm_p"] == "0.031" and placebo["holm_family"] == "1 arm: md_no_gen"
    # an arm in no declared family is a family of the undeclared arms present: here alone, uncorrected
    assert mine["holm_p"] == "0.031" and mine["holm_family"] == "1 arm: mine"
    assert mine["verdict"] == "arm faster"
    assert set(table.loc[table["metric"] == "held2", "holm_family"]) == {"-"}  # secondary: no family
    text = "\n".join(ladder_markdown(per_run, table, "dreamerv3", BUDGET, 1000))
    assert "(3 arms: dreamerv3_oracle, md, md_literal; 4 arms: dreamerv3_coverage," in text
    # without the later family's arm, the first family's readings are the same: adding arms moves nothing
    _, fewer = ladder_tables([r for r in runs if r.algo != "dreamerv3_coverage"], prefill=1000,
                             budget=BUDGET, n_boot=200)
    assert _holm_row(fewer, "dreamerv3_oracle")["holm_p"] == "0.094"


def test_holm_families_group_the_arms_present():
    assert holm_families(["md", "mine", "md_no_gen", "dreamerv3_guarded", "md_guarded"]) == [
        (["md"], ("dreamerv3_oracle", "md", "md_literal")),
        (["md_guarded"], ("dreamerv3_coverage", "md_identity_g", "md_online_psi", "md_guarded")),
        (["md_no_gen"], ("md_no_gen",)),
        (["mine", "dreamerv3_guarded"], ("mine", "dreamerv3_guarded"))]
    assert holm_families([]) == []
