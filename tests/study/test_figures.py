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
