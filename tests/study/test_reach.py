"""Reliable reach, the evaluation-return area and post-prefill hitting times on hand-made evaluations."""

import json
import math

import pandas as pd
import pytest

from md_bench.errors import DamagedFile
from md_bench.study.paired import Time
from md_bench.study.reach import format_reach, post_prefill_hits, reliable_reach, return_auc, ring_fractions
from md_bench.study.rundata import read_eval_episodes


def _evals(per_step, n=8, ring3=None, returns=None):
    """Evaluation rows: ``per_step`` maps step -> how many of ``n`` episodes reach ring 2 (at step 100)."""
    return pd.DataFrame(_rows(per_step, n, ring3, returns), columns=COLUMNS)


COLUMNS = ["step", "episode", "start_angle", "return", "length", "ring_max", "ring2_step", "ring3_step"]


def _rows(per_step, n=8, ring3=None, returns=None):
    rows = []
    for step, hits in per_step.items():
        for k in range(n):
            rows.append({"step": step, "episode": k, "start_angle": 2 * math.pi * k / n,
                         "return": (returns or {}).get(step, 50.0), "length": 500,
                         "ring_max": 2 if k < hits else 1,
                         "ring2_step": 100 if k < hits else None,
                         "ring3_step": None if ring3 is None else (300 if k < ring3.get(step, 0) else None)})
    return rows


def test_a_later_dip_resets_the_reach():
    # 2k passes (7/8) and so does 3k, but 4k dips to 5/8: the reach is 5k, where it then holds
    evals = _evals({1000: 0, 2000: 7, 3000: 8, 4000: 5, 5000: 7, 6000: 8})
    reach = reliable_reach(evals, ring=2)
    assert (reach.step, reach.censored, reach.last_step, reach.evaluations) == (5000, False, 6000, 6)
    assert reach.time == Time(5000.0, False)
    assert format_reach(reach) == "5k"


def test_failing_the_last_evaluation_is_censored_at_it():
    evals = _evals({1000: 8, 2000: 8, 3000: 6})
    reach = reliable_reach(evals, ring=2)
    assert reach.censored and reach.step is None and reach.last_step == 3000
    assert reach.time == Time(3000.0, True)
    assert format_reach(reach) == "> 3k (censored)"


def test_exactly_the_threshold_passes_and_just_below_fails():
    # 8 of 10 is exactly 80%: passes; 7 of 10 fails
    assert reliable_reach(_evals({1000: 7, 2000: 8}, n=10), ring=2).step == 2000
    assert reliable_reach(_evals({1000: 8, 2000: 7}, n=10), ring=2).censored
    # with 8 episodes, 6/8 = 75% fails and 7/8 passes; a 75% threshold lets 6/8 through
    assert reliable_reach(_evals({1000: 6, 2000: 7}), ring=2).step == 2000
    assert reliable_reach(_evals({1000: 6, 2000: 7}), ring=2, threshold=0.75).step == 1000


def test_reaching_later_than_within_steps_does_not_count():
    evals = _evals({1000: 8})
    evals.loc[evals.index[:2], "ring2_step"] = 501  # 6/8 within 500 steps
    assert reliable_reach(evals, ring=2).censored
    assert reliable_reach(evals, ring=2, within=501).step == 1000
    evals.loc[evals.index[:2], "ring2_step"] = 500  # the 500th step still counts
    assert reliable_reach(evals, ring=2).step == 1000


def test_negative_ring_steps_mean_never_like_null():
    evals = _evals({1000: 8})
    evals.loc[evals.index[:2], "ring2_step"] = -1
    table, _ = ring_fractions(evals, ring=2)
    assert table[["step", "episodes", "reached"]].values.tolist() == [[1000, 8, 6]]


def test_ring3_is_measured_on_its_own_column_and_offset_shifts_the_clock():
    evals = _evals({1000: 8, 2000: 8, 3000: 8}, ring3={1000: 2, 2000: 7, 3000: 8})
    assert reliable_reach(evals, ring=2).step == 1000
    assert reliable_reach(evals, ring=3).step == 2000
    shifted = reliable_reach(evals, ring=3, offset=1000)
    assert (shifted.step, shifted.last_step) == (1000, 2000)


def test_an_incomplete_evaluation_is_left_out_and_counted():
    evals = _rows({1000: 5, 2000: 8})
    torn = _rows({3000: 0})[:3]  # a run killed after 3 episodes of its last evaluation
    reach = reliable_reach(pd.DataFrame(evals + torn), ring=2)
    assert (reach.step, reach.last_step, reach.incomplete) == (2000, 2000, 1)
    # a resumed run that wrote an evaluation twice counts each episode once (the later row)
    again = _rows({2000: 0})
    assert reliable_reach(pd.DataFrame(evals + again), ring=2).censored


def test_held_reach_is_the_first_streak_and_a_final_dip_does_not_censor_it():
    # passes at 2k, 4k-6k and 8k; 7k and 9k dip. Sustained reach is censored (9k fails); the first
    # three passes in a row start at 4k; two in a row start at 4k too, one (any pass) at 2k
    evals = _evals({1000: 0, 2000: 8, 3000: 5, 4000: 7, 5000: 8, 6000: 8, 7000: 4, 8000: 8, 9000: 3})
    assert reliable_reach(evals, ring=2).censored
    held = reliable_reach(evals, ring=2, streak=3)
    assert (held.step, held.censored, held.last_step, held.evaluations) == (4000, False, 9000, 9)
    assert reliable_reach(evals, ring=2, streak=2).step == 4000
    assert reliable_reach(evals, ring=2, streak=1).step == 2000
    assert reliable_reach(evals, ring=2, streak=4).censored  # no four in a row
    # a passing tail shorter than the streak counts, as for sustained reach: held is never later than it
    tail = reliable_reach(_evals({1000: 0, 2000: 8, 3000: 5, 4000: 8, 5000: 8}), ring=2, streak=3)
    assert (tail.step, tail.censored) == (4000, False)
    assert reliable_reach(_evals({1000: 8, 2000: 8}), ring=2, streak=3).step == 1000  # fewer evals than k
    assert reliable_reach(_evals({1000: 8, 2000: 4}), ring=2, streak=3).censored
    # a streak before the tail wins over it
    early = _evals({1000: 8, 2000: 8, 3000: 8, 4000: 0, 5000: 8})
    assert reliable_reach(early, ring=2, streak=3).step == 1000
    # the offset shifts the held step like the sustained one
    assert reliable_reach(evals, ring=2, streak=3, offset=1000).step == 3000
    with pytest.raises(ValueError, match="streak"):
        reliable_reach(evals, ring=2, streak=0)


def test_no_evaluation_or_a_bad_threshold_is_an_error():
    with pytest.raises(ValueError, match="no complete evaluation"):
        reliable_reach(_evals({}), ring=2)
    with pytest.raises(ValueError, match="threshold"):
        reliable_reach(_evals({1000: 8}), ring=2, threshold=0.0)


def test_return_auc_is_the_trapezoid_over_the_span():
    # mean returns 0, 10, 30 at steps 0, 1k, 3k: (5 * 1000 + 20 * 2000) / 3000 = 15
    evals = _evals({0: 0, 1000: 0, 3000: 0}, returns={0: 0.0, 1000: 10.0, 3000: 30.0})
    assert return_auc(evals) == pytest.approx(15.0)
    # episodes are averaged first: returns 0 and 20 at one step give a mean of 10
    one = _evals({1000: 0}, n=2)
    one["return"] = [0.0, 20.0]
    assert return_auc(one) == pytest.approx(10.0)
    assert math.isnan(return_auc(_evals({})))


def _episodes(rows):
    return pd.DataFrame(rows, columns=["step", "length", "ring2_step", "ring3_step"])


def test_post_prefill_hits_ignore_the_prefill_and_start_the_clock_after_it():
    # prefill 1000 = two 500-step episodes; the prefill's ring-2 hit at env step 100 does not count
    eps = _episodes([(500, 500, 100, -1), (1000, 500, -1, -1), (1500, 500, 40, -1), (2000, 500, 10, -1)])
    hits = post_prefill_hits(eps, prefill=1000, budget=15_000)
    assert hits[2] == Time(40.0, False)  # env step 1040 -> 40 on the post-prefill clock
    assert hits[3] == Time(14_000.0, True)  # never: censored at the budget after the prefill
    assert post_prefill_hits(_episodes([]), prefill=1000, budget=15_000)[2] == Time(14_000.0, True)


def test_eval_episodes_are_read_from_the_run_with_a_torn_last_row_skipped(tmp_path):
    path = tmp_path / "eval_episodes.jsonl"
    rows = [json.dumps({**row, "ring3_step": None}) for row in _rows({2000: 8, 1000: 6})]
    path.write_text("\n".join(rows) + "\n" + '{"step": 3000, "episode": 0, "ret')  # killed mid-row
    evals = read_eval_episodes(path)
    assert evals["step"].tolist() == [1000] * 8 + [2000] * 8
    assert evals["episode"].tolist()[:3] == [0, 1, 2]
    assert reliable_reach(evals, ring=2).step == 2000
    assert reliable_reach(evals, ring=3).censored
    assert read_eval_episodes(tmp_path / "missing.jsonl").empty


def test_a_damaged_row_inside_eval_episodes_is_named(tmp_path):
    path = tmp_path / "eval_episodes.jsonl"
    path.write_text(json.dumps(_rows({1000: 8})[0]) + "\nnot json\n" + json.dumps(_rows({1000: 8})[1]) + "\n")
    with pytest.raises(DamagedFile, match="eval_episodes.jsonl: line 2 is not a JSON object"):
        read_eval_episodes(path)
