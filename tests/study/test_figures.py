"""Start positions decoded back to metres, and the figures render to PNGs that decode."""

import math

import matplotlib.image
import numpy as np
import pandas as pd

import md_envs
from md_bench.study.figures import (
    PooledSnapshot,
    plot_curves,
    plot_hitting_vs_difficulty,
    plot_starts,
    start_positions,
)
from md_envs.three_ring.geometry import RingGeometry


def test_state_obs_maps_back_to_metres():
    env = md_envs.make("three_ring", obs_type="state")
    obs, info = env.reset(seed=0, options={"angle": 1.0})
    np.testing.assert_allclose(start_positions(obs[None], RingGeometry())[0], info["position"], atol=1e-6)


def test_pixel_obs_ball_centroid_is_within_a_centimetre():
    env = md_envs.make("three_ring", obs_type="pixels")
    for angle in (0.3, 2.0, 4.5):
        obs, info = env.reset(seed=0, options={"angle": angle})
        for _ in range(20):  # move off the centre line so the check is not only on ring 1's circle
            obs, _, _, _, info = env.step(np.array([math.cos(angle), math.sin(angle)], np.float32))
        found = start_positions(obs[None], RingGeometry())[0]
        assert np.hypot(*(found - info["position"])) < 0.01, (angle, found, info["position"])


def test_figures_save_as_png(tmp_path):
    geometry = RingGeometry()
    rng = np.random.default_rng(0)
    snaps = [PooledSnapshot("md", 500 * k, rng.uniform(-1, 1, (50, 2)), rng.random(50) < 0.5, 2)
             for k in range(1, 4)]
    fig = plot_starts({"md": snaps, "dreamerv3": snaps[:2]}, geometry)
    fig.savefig(tmp_path / "starts.png")
    steps = np.arange(500, 3001, 500.0)
    fig = plot_curves({"md": [(steps, steps / 100)]}, {"md": [(steps, np.ones_like(steps))]},
                      {"expert": 280.0, "random": 50.0}, 3000)
    fig.savefig(tmp_path / "curves.png")
    for name in ("starts.png", "curves.png"):
        image = matplotlib.image.imread(tmp_path / name)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100


def test_hitting_vs_difficulty_saves_as_png(tmp_path):
    rows = []
    for level, base in (("easy", 2000.0), ("medium", 6000.0)):
        for algo, scale in (("md", 1.0), ("dreamerv3", 1.5), ("random", 9.0)):
            med = min(base * scale, 15000.0)
            row = {"difficulty": level, "algo": algo, "runs": 5}
            for ring, factor in ((2, 1.0), (3, 2.0)):
                value = min(med * factor, 15000.0)
                row.update({f"ring{ring}_median": value, f"ring{ring}_median_ci_low": value / 2,
                            f"ring{ring}_median_ci_high": min(value * 2, 15000.0),
                            f"ring{ring}_censored": 5 if value >= 15000.0 else 0})
            rows.append(row)
    fig = plot_hitting_vs_difficulty(pd.DataFrame(rows), ["easy", "medium"], 15000)
    fig.savefig(tmp_path / "hitting.png")
    image = matplotlib.image.imread(tmp_path / "hitting.png")
    assert image.ndim == 3 and image.shape[1] > 500


def _difficulty_rows():
    rows, hits = [], []
    for level, base in (("easy", 2000.0), ("medium", 6000.0)):
        for algo, scale in (("md", 1.0), ("dreamerv3", 3.0)):
            med = min(base * scale, 15000.0)
            row = {"difficulty": level, "algo": algo, "runs": 3}
            for ring in (2, 3):
                censored = med >= 15000.0
                row.update({f"ring{ring}_median": med, f"ring{ring}_median_ci_low": med / 2,
                            f"ring{ring}_median_ci_high": 15000.0,
                            f"ring{ring}_censored": 3 if censored else 0})
                for seed in range(3):
                    hits.append({"difficulty": level, "algo": algo, "seed": seed, "ring": ring,
                                 "first_hit_step": None if censored else med, "censored": censored})
            rows.append(row)
    return pd.DataFrame(rows), pd.DataFrame(hits)


def test_hitting_vs_difficulty_is_categorical_with_seeds_and_open_censored_marks():
    summary, hits = _difficulty_rows()
    fig = plot_hitting_vs_difficulty(summary, ["easy", "medium"], 15000, hits=hits)
    ax = fig.axes[0]
    # No line joins the levels: the only lines are the budget guide (two points, horizontal).
    assert all(len(set(line.get_ydata())) == 1 for line in ax.get_lines())
    # Per-seed dots: 2 algos x 2 levels of 3 seeds each, those never reaching it as open triangles.
    offsets = [c.get_offsets() for c in ax.collections if len(c.get_offsets()) == 3]
    assert len(offsets) >= 3
    # dreamerv3 on medium is censored (18000 -> the budget): its median diamond is hollow (white face).
    faces = [tuple(c.get_facecolor()[0][:3]) for c in ax.collections
             if len(c.get_offsets()) and c.get_paths() and len(c.get_facecolor())]
    assert (1.0, 1.0, 1.0) in faces
    # The legend is the figure's, under the panels, not inside an axes over the points.
    assert not ax.get_legend() and fig.legends


def test_reached_fraction_is_the_share_of_runs_whose_ring_was_reached():
    from md_bench.study.figures import reached_fraction

    grid = np.array([0.0, 100.0, 200.0, 300.0])
    runs = [(np.array([50.0, 150.0, 250.0]), np.array([1, 2, 3])),  # ring 2 at 150, ring 3 at 250
            (np.array([50.0, 150.0, 250.0]), np.array([1, 1, 2])),  # ring 2 at 250, never ring 3
            (np.array([50.0, 150.0, 250.0]), np.array([1, 1, 1]))]  # never
    np.testing.assert_allclose(reached_fraction(runs, 2, grid), [0, 0, 1 / 3, 2 / 3])
    np.testing.assert_allclose(reached_fraction(runs, 3, grid), [0, 0, 0, 1 / 3])


def test_landscape_has_one_colour_scale_per_quantity_and_replayed_starts_sit_on_top():
    from md_bench.study.figures import plot_landscape
    from md_bench.study.landscape import Landscape

    xs = np.linspace(-1, 1, 21)
    maps_a = {"V": np.full((21, 21), 0.2), "Psi@0": np.full((21, 21), 0.4), "Psi@90": np.full((21, 21), 0.6)}
    maps_b = {"V": np.full((21, 21), 0.3)}
    rows = [("md seed 0", Landscape("md", 100, xs, xs, maps_a, np.array([[0.5, 0.0], [0.0, 0.5]])), None),
            ("dreamerv3 seed 0", Landscape("dreamerv3", 100, xs, xs, maps_b, np.empty((0, 2))), None)]
    fig = plot_landscape(rows, RingGeometry())
    clims = {}
    for ax in fig.axes:
        for image in ax.get_images():
            clims.setdefault(ax.get_title()[:3], set()).add(image.get_clim())
    assert clims["V"] == {(0.2, 0.3)}  # both rows' V on one scale
    assert clims["Psi"] == {(0.4, 0.6)}  # every anchor's Psi on one scale
    snaps = [PooledSnapshot("md", 500, np.zeros((4, 2)), np.array([True, True, False, False]), 1)]
    fig = plot_starts({"md": snaps}, RingGeometry())
    order = [c.get_zorder() for c in fig.axes[0].collections if len(c.get_offsets()) == 2]
    assert order == sorted(order) and len(order) == 2  # generated first, replayed over them
