"""The ladder figure draws each pair's ratio where the statistics put it, and the evaluation curves' data."""

import math

import matplotlib.image
import pandas as pd
from matplotlib.collections import LineCollection, PathCollection
from matplotlib.colors import to_rgba

from md_bench.study.ladder_figures import evaluation_frame, plot_evaluation, plot_ladder, tick_label


def _per_run() -> pd.DataFrame:
    rows = [  # algo, seed, reach2 (censored?), auc
        ("dreamerv3", 0, 20000, False, 100.0), ("dreamerv3", 1, 30000, True, 50.0),
        ("dreamerv3", 2, 10000, False, 200.0), ("md", 0, 10000, False, 160.0), ("md", 1, 15000, False, 80.0),
        ("md", 2, 30000, True, 150.0), ("md_literal", 1, 30000, True, 40.0),
    ]
    out = []
    for algo, seed, reach, censored, auc in rows:
        row = {"algo": algo, "seed": seed, "auc": auc}
        for metric in ("reach2", "reach3", "held2", "held3"):
            row[metric], row[f"{metric}_censored"] = reach, censored
        out.append(row)
    return pd.DataFrame(out)


def _points(ax) -> dict[tuple[float, float], str | None]:
    """(x, y) of every scatter marker -> its pair kind (the artist's gid)."""
    return {(round(float(x), 3), round(float(y), 3)): c.get_gid() for c in ax.collections
            if isinstance(c, PathCollection) for x, y in c.get_offsets()}


def test_ladder_figure_puts_each_pair_at_its_log2_ratio_with_bounds_and_table_text(tmp_path):
    table = pd.DataFrame([{"metric": "reach2", "arm": "md", "median_ratio": "≥ 2.00x [1.33x, ≥ 3.00x]",
                           "wilcoxon_p": "0.750 (exact, 3 pairs)", "holm_p": "1.000"},
                          {"metric": "held2", "arm": "md", "median_ratio": "≥ 2.00x [1.33x, ≥ 3.00x]",
                           "wilcoxon_p": "0.750 (exact, 3 pairs)", "holm_p": "-"},
                          {"metric": "auc", "arm": "md", "wilcoxon_p": "-",
                           "median_ratio": "+13.3 [-70.0, +60.0] (mean difference)"}])
    fig = plot_ladder(_per_run(), table, "dreamerv3", 30000)
    ring2, _, area, held2, _, legend = fig.axes
    assert [t.get_text() for t in ring2.get_xticklabels()] == ["Mind Dreamer", "md_literal"]
    # seeds 0, 1, 2 sit at -0.28, 0, +0.28 of their arm in every panel
    points = _points(ring2)
    assert points == {(-0.28, 1.0): "exact",  # seed 0: 20k / 10k = 2x, log2 = 1
                      (0.0, round(math.log2(30000 / 15000), 3)): "ref_censored",  # seed 1: >= 2x
                      (0.28, round(math.log2(10000 / 30000), 3)): "arm_censored",  # seed 2: <= 1/3x
                      (1.0, 0.0): "both_censored"}  # md_literal seed 1: a tie at 1
    faces = {c.get_gid(): c.get_facecolor() for c in ring2.collections if isinstance(c, PathCollection)}
    assert faces["both_censored"].size == 0 or faces["both_censored"][0, 3] == 0  # drawn open
    assert tuple(faces["exact"][0]) == to_rgba("#D55E00")  # Mind Dreamer's colour, filled
    bars = [c.get_segments()[0] for c in ring2.collections if isinstance(c, LineCollection)]
    assert [round(float(seg[0, 1]), 3) for seg in bars] == [1.0, 0.0]  # medians: log2 of (2x, 1x, 1/3x); tie
    texts = [t.get_text() for t in ring2.texts]
    # copied from the table; a primary row adds its Holm p, a secondary one (held2: "-") does not
    assert texts[0] == "≥ 2.00x\np 0.750\nHolm 1.000\n3 pairs" and texts[1] == "1 pairs"
    assert held2.texts[0].get_text() == "≥ 2.00x\np 0.750\n3 pairs"
    area_points = _points(area)
    assert set(area_points) == {(-0.28, 60.0), (0.0, 30.0), (0.28, -50.0), (1.0, -10.0)}  # arm - reference
    area_bars = [round(float(c.get_segments()[0][0, 1]), 3) for c in area.collections
                 if isinstance(c, LineCollection)]
    assert area_bars == [13.333, -10.0]  # means over pairs
    assert area.texts[0].get_text() == "+13.3\n3 pairs"
    assert set(_points(held2)) == set(points)  # the same pairs in the held panels (same times here)
    assert not legend.axison
    fig.savefig(tmp_path / "ladder.png")
    assert matplotlib.image.imread(tmp_path / "ladder.png").shape[2] in (3, 4)


def _evals() -> pd.DataFrame:
    rows = []
    table = ((1000, [(-1, -1), (-1, -1)]), (2000, [(40, 600), (-1, -1)]), (3000, [(10, 20), (5, 400)]))
    for step, rings in table:
        for episode, (r2, r3) in enumerate(rings):
            rows.append({"step": step, "episode": episode, "return": float(step / 100 + episode),
                         "ring2_step": r2, "ring3_step": r3})
    rows.append({"step": 4000, "episode": 0, "return": 1.0, "ring2_step": 1, "ring3_step": 1})  # incomplete
    return pd.DataFrame(rows)


def test_evaluation_frame_counts_rings_within_500_steps_over_complete_evaluations():
    frame = evaluation_frame(_evals())
    assert frame["step"].tolist() == [1000, 2000, 3000]  # 4000 has 1 of 2 episodes: left out
    assert frame["return"].tolist() == [10.5, 20.5, 30.5]
    assert frame["ring2"].tolist() == [0.0, 0.5, 1.0]
    assert frame["ring3"].tolist() == [0.0, 0.0, 1.0]  # 600 is past 500 steps
    assert evaluation_frame(pd.DataFrame()).empty


def test_evaluation_figure_draws_the_mean_over_seeds_and_the_threshold(tmp_path):
    one = evaluation_frame(_evals())
    other = one.assign(ring2=[0.0, 1.0, 1.0], **{"return": [0.5, 0.5, 0.5]})
    fig = plot_evaluation({"md": [one, other], "dreamerv3": [one.iloc[:2]]}, 4000)
    ret, ring2, ring3 = fig.axes
    thick = {line.get_label(): line for line in ring2.get_lines() if line.get_linewidth() == 1.8}
    assert thick["Mind Dreamer (2 seeds)"].get_ydata().tolist() == [0.0, 0.75, 1.0]
    assert thick["DreamerV3 (1 seed)"].get_xdata().tolist() == [1000, 2000]
    mean_return = [line for line in ret.get_lines() if line.get_label() == "Mind Dreamer (2 seeds)"][0]
    assert mean_return.get_ydata().tolist() == [5.5, 10.5, 15.5]
    assert any(line.get_ydata()[0] == 0.8 and line.get_linestyle() == ":" for line in ring3.get_lines())
    fig.savefig(tmp_path / "evaluation.png")
    assert matplotlib.image.imread(tmp_path / "evaluation.png").shape[2] in (3, 4)


def test_every_arm_of_the_ladder_has_a_colour_of_its_own_in_one_figure():
    """Eight arms, two pairs of which hash to one colour (oracle/coverage, md_literal/md_online_psi)."""
    one = evaluation_frame(_evals())
    arms = ["dreamerv3", "dreamerv3_oracle", "md", "md_literal", "dreamerv3_coverage", "md_identity_g",
            "md_online_psi", "md_guarded"]
    fig = plot_evaluation({arm: [one] for arm in arms}, 4000)
    thick = [line for line in fig.axes[0].get_lines() if line.get_linewidth() == 1.8]
    assert len(thick) == len(arms) and len({to_rgba(line.get_color()) for line in thick}) == len(arms)
    colours = {line.get_label().split(" (")[0]: to_rgba(line.get_color()) for line in thick}
    assert colours["DreamerV3"] == to_rgba("#0072B2") and colours["Mind Dreamer"] == to_rgba("#D55E00")
    # the first arms keep their committed figures' colours whichever arms stand beside them
    first = plot_evaluation({arm: [one] for arm in arms[:4]}, 4000)
    for line in first.axes[0].get_lines():
        if line.get_linewidth() == 1.8:
            assert to_rgba(line.get_color()) == colours[line.get_label().split(" (")[0]]
    assert colours["dreamerv3_oracle"] == to_rgba("#56B4E9") and colours["md_literal"] == to_rgba("#CC79A7")
    per_run = pd.concat([_per_run().assign(algo=arm) for arm in arms], ignore_index=True)
    per_run = per_run.drop_duplicates(["algo", "seed"])
    table = pd.DataFrame(columns=["metric", "arm", "median_ratio", "wilcoxon_p", "holm_p"])
    ring2 = plot_ladder(per_run, table, "dreamerv3", 30000).axes[0]
    faces = {to_rgba(tuple(c.get_facecolor()[0])) for c in ring2.collections
             if isinstance(c, PathCollection) and c.get_gid() == "exact"}
    assert len(faces) == len(arms) - 1  # every arm but the reference: one colour each


def test_tick_labels_wrap_long_arm_ids_after_underscores():
    assert tick_label("dreamerv3_coverage") == "dreamerv3_\ncoverage"
    assert tick_label("md_identity_g") == "md_\nidentity_g"
    assert tick_label("md_literal") == "md_literal" and tick_label("Mind Dreamer") == "Mind Dreamer"
