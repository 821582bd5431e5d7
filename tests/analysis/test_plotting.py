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
