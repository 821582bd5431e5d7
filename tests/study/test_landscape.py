"""The relay landscape: exact grid observations, every MD head on a trained checkpoint, peaks, the figure."""

import math

import matplotlib.image
import numpy as np
import pytest

import md_envs
from md_bench.study.figures import plot_landscape
from md_bench.study.landscape import (
    ANCHOR_ANGLES_DEG,
    GRID,
    LANDSCAPE_FILE,
    Landscape,
    _grid_observations,
    compute_landscape,
    landscape_of,
    landscape_rows,
    read_landscape,
)
from md_bench.training import resolve_config, train
from md_envs.three_ring.geometry import RingGeometry

SHORT = [
    "env.obs=state", "run.steps=400", "run.prefill=300", "run.train_ratio=16", "replay.batch_size=4",
    "replay.batch_length=16", "run.eval_every=400", "run.eval_episodes=1", "run.log_every=5",
    "run.starts_every=10", "run.tensorboard=false", "run.progress=false", "agent.actor_critic.horizon=5",
    "agent.md.target_every=5",  # the slow relay targets that Psi reads move within the 25 updates
]


@pytest.fixture(scope="module")
def md_run(tmp_path_factory):
    """A few updates of MD on the easy level's state observations: a real checkpoint with every head."""
    out = tmp_path_factory.mktemp("landscape") / "run"
    assert train(resolve_config("md", "tiny", "three_ring_easy", SHORT), out).status == "done"
    return out


@pytest.mark.parametrize("obs_type", ["state", "pixels"])
def test_grid_observation_is_what_the_env_shows_for_a_resting_ball(obs_type):
    env = md_envs.make("three_ring_easy", obs_type=obs_type)
    for angle in (0.3, 2.5):
        obs, info = env.reset(seed=0, options={"angle": angle})  # at rest on ring 1's centre line
        np.testing.assert_array_equal(_grid_observations(env, info["position"][None].astype(np.float64))[0],
                                      obs)


def test_landscape_of_a_trained_checkpoint_reads_replay_posteriors_by_position(md_run):
    from md_bench.study.checkpoints import load_run_agent, replay_streams
    from md_bench.study.landscape import BIN, bin_counts

    land = landscape_of(md_run, 400)
    assert (md_run / LANDSCAPE_FILE).exists() and land.algo == "md" and land.env_step == 400
    assert land.source == "replay"  # state observations and the run's replay chunks: the default source
    assert list(land.maps) == ["V", "U", "I"] + [f"Psi@{a:g}" for a in ANCHOR_ANGLES_DEG]
    geometry = md_envs.make("three_ring_easy").unwrapped.geometry
    half = geometry.field_half_size
    loaded = load_run_agent(md_run)
    rows = np.concatenate([s["obs"] for s in replay_streams(loaded, md_run, "test")])[:, :2] * half
    loaded.env.close()
    # every replay row up to the checkpoint is counted once, in the bin of its true position
    np.testing.assert_array_equal(land.counts, bin_counts(rows, half))
    assert land.counts.sum() == len(rows) == 400 and len(land.xs) == round(2 * half / BIN)
    for m in land.maps.values():  # a value exactly where rows fell, NaN elsewhere
        np.testing.assert_array_equal(np.isfinite(m), land.counts > 0)
    # Psi's anchors are replay rows of ring 1, the nearest to the anchor points on its centre line
    assert (geometry.ring_of(land.anchors) == 1).all()
    again = compute_landscape(md_run)  # one fixed draw of the posteriors: the same map
    assert all(np.array_equal(again.maps[k], land.maps[k], equal_nan=True) for k in land.maps)
    saved = read_landscape(md_run / LANDSCAPE_FILE)
    assert saved.source == "replay"
    assert all(np.array_equal(saved.maps[k], land.maps[k], equal_nan=True) for k in land.maps)
    rows_out = landscape_rows(land, geometry)
    assert all(r["source"] == "replay" and math.isfinite(r["ring_1"]) for r in rows_out)


def test_held_landscape_encodes_a_resting_ball_on_a_grid(md_run):
    land = compute_landscape(md_run, source="held")
    assert land.source == "held" and land.counts is None
    assert all(m.shape == (GRID, GRID) and np.isfinite(m).all() for m in land.maps.values())
    c1 = 0.34  # the anchors sit on ring 1's centre line at their angles
    np.testing.assert_allclose(land.anchors, [[c1 * math.cos(math.radians(a)), c1 * math.sin(math.radians(a))]
                                              for a in ANCHOR_ANGLES_DEG], atol=1e-6)
    assert all(np.ptp(m) > 0 for m in land.maps.values())  # every map varies over the field
    again = compute_landscape(md_run, source="held")  # deterministic: mode latents, no sampling
    assert all(np.array_equal(again.maps[k], land.maps[k]) for k in land.maps)


def test_ring_stats_of_a_map_by_hand():
    from md_bench.study.landscape import ring_stats

    geometry = RingGeometry()  # walls at 0.22, 0.46, 0.70, 0.94 m
    xs = np.linspace(-0.94, 0.94, GRID)
    x, y = np.meshgrid(xs, xs)
    r = np.hypot(x, y)
    values = np.select([r < 0.46, r < 0.70], [1.0, 4.0], 10.0)  # constant per ring
    stats = ring_stats(values, xs, geometry)
    assert (stats["ring_1"], stats["ring_2"], stats["ring_3"]) == (1.0, 4.0, 10.0)
    assert stats["ring_range"] == 9.0 and stats["between_var"] == pytest.approx(np.var([1.0, 4.0, 10.0]))
    assert stats["best_ring"] == 3
    flat = ring_stats(np.full_like(values, 2.5), xs, geometry)  # a map that cannot tell the rings apart
    assert flat["ring_range"] == 0.0 and flat["between_var"] == 0.0 and flat["ring_contrast"] == 0.0


def test_a_committed_run_without_checkpoint_uses_its_saved_landscape(md_run, tmp_path):
    land = landscape_of(md_run, 400)
    committed = tmp_path / "committed"  # what git keeps of a run: no checkpoint/, no replay/
    committed.mkdir()
    for name in ("run.json", LANDSCAPE_FILE):
        (committed / name).write_bytes((md_run / name).read_bytes())
    again = landscape_of(committed, 400)
    assert again.source == land.source
    assert all(np.array_equal(again.maps[k], land.maps[k], equal_nan=True) for k in land.maps)
    assert landscape_of(tmp_path / "nothing", 400) is None


def test_landscape_figure_decodes(md_run, tmp_path):
    land = landscape_of(md_run, 400)
    geometry = md_envs.make("three_ring_easy").unwrapped.geometry
    v_only = Landscape("dreamerv3", 400, land.xs, land.ys, {"V": land.maps["V"]}, np.zeros((0, 2)))
    starts = np.array([[0.4, 0.2], [1.5, 0.0], [-0.6, 0.1]])
    fig = plot_landscape([("Mind Dreamer seed 0", land, starts), ("DreamerV3 seed 0", v_only, None)],
                         geometry)
    fig.savefig(tmp_path / "landscape.png", dpi=60)
    image = matplotlib.image.imread(tmp_path / "landscape.png")
    assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 600
    assert image[..., :3].std() > 0.05  # drawn, not blank


def test_peak_and_gateway_contrast_of_a_map_placed_by_hand():
    geometry = RingGeometry()  # gateways at 22.5 deg on wall 1 (0.46 m) and 202.5 deg on wall 2 (0.70 m)
    xs = np.linspace(-0.94, 0.94, GRID)
    x, y = np.meshgrid(xs, xs)
    gate = 0.46 * np.array([math.cos(math.pi / 8), math.sin(math.pi / 8)])
    opposite = 0.82 * np.array([math.cos(1.9), math.sin(1.9)])  # ring 3, far from both gateways
    land = Landscape("md", 0, xs, xs, {"at gate": -np.hypot(x - gate[0], y - gate[1]),
                                       "away": -np.hypot(x - opposite[0], y - opposite[1])}, np.zeros((0, 2)))
    at_gate, away = landscape_rows(land, geometry)
    spacing = xs[1] - xs[0]
    assert at_gate["peak_gateway_distance"] <= spacing / math.sqrt(2) + 1e-9  # the grid point next to it
    assert at_gate["gateway_z"] > 0  # high around gateway 1, though low around gateway 2 (far from it)
    assert away["peak_ring"] == 3 and away["peak_gateway_distance"] > 0.5 and away["gateway_z"] < 0
