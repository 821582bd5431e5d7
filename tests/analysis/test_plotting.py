"""Figure cosmetics: DMC returns 0..1000, env-step ticks in k/M, threshold line and hitting marks, legends
with sources and seed counts, aggregate panels that never cut a point estimate."""

import numpy as np

from md_bench.analysis.labels import Names
from md_bench.analysis.plotting import plot_aggregates, plot_learning_curves


def test_learning_curves_axes_threshold_marks_and_legend(make_tidy):
    steps = [0, 250_000, 500_000, 750_000, 1_000_000]
    curves = make_tidy(
        {
            ("dreamerv3", "walker_walk", 0): (steps, [0, 400, 800, 900, 1000]),
            ("dreamerv3", "walker_walk", 1): (steps, [0, 400, 800, 900, 1000]),
            ("md_h15", "walker_walk", 0): (steps, [0, 950, 1000, 1000, 1000]),
        }
    )
    names = Names({"dreamerv3": "Dreamer V3 (p.json.gz, 2 seeds)", "md_h15": "MD (runs, 1 seed)"})
    fig = plot_learning_curves(
        curves, reps=10, names=names, thresholds={"walker_walk": 900.0}, threshold_label="90% of max"
    )
    ax = fig.axes[0]
    # DMC returns up to 1000, with room under 0 for the rows of hitting triangles.
    lo, hi = ax.get_ylim()
    assert hi == 1000.0 and -200 < lo < 0
    fmt = ax.xaxis.get_major_formatter()
    assert [fmt(x, 0) for x in (0, 250_000, 1_000_000)] == ["0", "250k", "1M"]
    assert any(line.get_ydata()[0] == 900.0 and line.get_linestyle() == ":" for line in ax.get_lines())
    # The seed means reach 900 at 750k (dreamerv3) and 250k (md_h15, 950): one triangle each, in a row of
    # its own at the panel's foot (axes fraction), so two hits at the same step cannot hide each other.
    marks = sorted(
        (float(line.get_xdata()[0]), float(line.get_ydata()[0]))
        for line in ax.get_lines()
        if line.get_marker() == "^"
    )
    assert [x for x, _ in marks] == [250_000.0, 750_000.0]
    rows = [y for _, y in sorted(marks, key=lambda m: m[0] == 250_000.0)]  # dreamerv3's row, then md_h15's
    assert rows[0] < rows[1] < 0.2
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend == ["Dreamer V3 (p.json.gz, 2 seeds)", "MD (runs, 1 seed)", "90% of max"]


def test_aggregate_panels_leave_room_around_every_point_estimate():
    # An optimality gap of exactly 0 with a zero-width interval used to sit on the panel's left edge.
    points = {"dreamerv3": np.array([1.0, 1.0, 1.0, 0.0]), "md_h15": np.array([0.8, 0.8, 0.8, 0.2])}
    intervals = {m: np.stack([p, p]) for m, p in points.items()}
    fig = plot_aggregates(points, intervals, "score", Names({"md_h15": "MD"}))
    for j, ax in enumerate(fig.axes):
        lo, hi = ax.get_xlim()
        for p in points.values():
            assert lo < p[j] < hi
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == ["Dreamer V3", "MD"]


def test_figure_size_columns_and_per_task_y_range(make_tidy):
    steps = [0, 10_000, 20_000]
    tasks = ("walker_walk", "hopper_hop", "cheetah_run")
    curves = make_tidy({("dreamerv3", t, 0): (steps, [0, 5, 10]) for t in tasks})
    ylim = ["auto", ("walker_walk", 0.0, 20.0)]
    fig = plot_learning_curves(curves, reps=5, width=3.25, columns=2, ylim=ylim)
    assert fig.get_figwidth() == 3.25
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(fig.axes) == 4 and len(visible) == 3  # 2 columns x 2 rows, one panel left empty
    by_title = {ax.get_title(): ax for ax in visible}
    assert by_title["Walker Walk"].get_ylim() == (0.0, 20.0)  # TASK=LO:HI
    assert by_title["Hopper Hop"].get_ylim()[1] < 100  # auto: fitted to returns of at most 10, not 0-1000
    shifted = plot_learning_curves(curves, reps=5, shift={"dreamerv3": 5_000.0})
    assert shifted.axes[0].get_lines()[0].get_xdata()[0] == -5_000.0  # a binned point drawn at its centre


def test_figure_options_refuse_bad_values_with_one_line(capsys):
    import argparse

    import pytest

    from md_bench.analysis.commands import register

    parser = argparse.ArgumentParser(prog="md-bench")
    register(parser.add_subparsers(required=True))
    bad_values = (["--figsize", "wide"], ["--figsize", "0,1"], ["--columns", "0"], ["--ylim", "a=5:1"])
    for bad in bad_values:
        with pytest.raises(SystemExit) as exit_info:
            parser.parse_args(["plots", "x.csv", *bad])
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("md-bench plots: error:")
    args = parser.parse_args(["plots", "x.csv", "--figsize", "column", "--ylim", "auto", "--ylim", "a=0:1"])
    assert args.figsize == (3.25, None) and args.ylim == ["auto", ("a", 0.0, 1.0)]
