"""md-bench study frozen: the measures on hand-built cases, the replay it builds, and the whole command."""

import csv
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

import md_envs
from md_bench.cli import main
from md_bench.study import frozen
from md_bench.study.frozen_report import read_seeds
from md_envs.three_ring.geometry import RingGeometry

MEDIUM = RingGeometry(gateway_angles=(math.radians(22.5), math.radians(22.5)))  # as the medium level
TINY = ["--seeds", "0,", "--updates", "10", "--gen-steps", "4", "--random-episodes", "2",
        "--expert-episodes", "1", "--episode-steps", "60", "--anchors", "8"]


def _polar(r: float, deg: float) -> list[float]:
    return [r * math.cos(math.radians(deg)), r * math.sin(math.radians(deg))]


def test_decode_fractions_by_hand():
    points = np.array([
        _polar(0.34, 180.0),  # ring 1, far from both gateways
        _polar(0.46, 22.5),  # gateway 1->2's centre: radius 0.46 counts as ring 2
        _polar(0.82, 270.0),  # ring 3
        _polar(0.10, 90.0),  # inside the inner wall: off the rings
        [1.2, 0.0],  # beyond the outer wall and off the square field
    ])
    anchors = np.zeros_like(points)
    out = frozen.decode_fractions(points, anchors, MEDIUM, area_share=0.25)
    assert (out["ring_1"], out["ring_2"], out["ring_3"]) == (0.2, 0.2, 0.2)
    assert out["off_rings"] == pytest.approx(0.4) and out["off_field"] == pytest.approx(0.2)
    assert out["gateway"] == pytest.approx(1 / 3)  # one of the three on-ring points
    assert out["enrichment"] == pytest.approx((1 / 3) / 0.25)
    assert out["median_anchor_distance"] == pytest.approx(0.46)  # distances 0.34, 0.46, 0.82, 0.10, 1.20


def test_gateway_area_share_is_two_whole_discs_over_the_rings():
    # both 0.12 m discs lie inside the rings and touch without overlapping (centres 0.24 m apart)
    expected = 2 * 0.12 ** 2 / (0.94 ** 2 - 0.22 ** 2)
    assert frozen.gateway_area_share(MEDIUM) == pytest.approx(expected, rel=2e-3)
    assert frozen.gateway_area_share(RingGeometry()) == pytest.approx(expected, rel=2e-3)  # opposite sides


def test_binned_map_and_ring_means_by_hand():
    positions = np.array([[0.31, 0.05], [0.39, 0.01], [0.55, 0.05], [-0.85, 0.05], [0.0, 0.0]])
    values = np.array([1.0, 3.0, 10.0, 20.0, 99.0])
    psi, xs = frozen.binned_map(values, positions, half=1.0, size=0.1)
    assert psi.shape == (20, 20) and xs[0] == pytest.approx(-0.95) and xs[-1] == pytest.approx(0.95)
    row = 10  # y in [0, 0.1)
    assert psi[row, 13] == pytest.approx(2.0)  # the bin [0.3, 0.4): the mean of 1 and 3
    assert psi[row, 15] == 10.0 and psi[row, 1] == 20.0 and psi[row, 10] == 99.0
    assert np.isfinite(psi).sum() == 4
    means = frozen.ring_bin_means(psi, xs, MEDIUM)
    # bin centres (0.35, 0.05): ring 1, (0.55, 0.05): ring 2, (-0.85, 0.05): ring 3, (0.05, 0.05): off
    assert (means["psi_ring_1"], means["psi_ring_2"], means["psi_ring_3"]) == (2.0, 10.0, 20.0)
    assert means["ring_range"] == 18.0 and means["between_var"] == pytest.approx(np.var([2.0, 10.0, 20.0]))
    assert means["ring_contrast"] == pytest.approx(18.0 / np.std([2.0, 10.0, 20.0]))
    assert means["best_ring"] == 3


def test_flattening_compares_the_last_tenth_with_the_tenth_before():
    series = np.r_[np.full(16, 5.0), 2.0, 2.0, 1.0, 1.0]
    assert frozen.flattening(series) == pytest.approx(-0.5)
    assert frozen.flattening(np.full(30, 3.0)) == 0.0
    assert math.isnan(frozen.flattening(np.array([1.0])))


def _row(**changes):
    row = {"seed": 0, "gen_steps": 5, "peak_ring": 2, "peak_gateway_distance": 0.05, "gateway_z": 1.0,
           "ring_contrast": 0.1, "best_ring": 2, "g_enrichment": 3.0, "g_ring_1": 0.5, "g_ring_2": 0.3,
           "g_ring_3": 0.1, "g_off_rings": 0.1, "g_gateway": 0.2, "g_gateway_area": 0.07}
    row = {**row, **changes}
    return {**row, "psi_class": frozen.classify_psi(row), "g_class": frozen.classify_outputs(row)}


def test_where_the_maximiser_lies_follows_the_rules():
    assert frozen.classify_psi(_row()) == "gateways"
    assert frozen.classify_psi(_row(gateway_z=0.2)) == "nowhere distinct"  # at a gateway, but no contrast
    assert frozen.classify_psi(_row(peak_gateway_distance=0.3, ring_contrast=0.9)) == "ring 2"
    assert frozen.classify_outputs(_row()) == "gateways"
    assert frozen.classify_outputs(_row(g_enrichment=1.0)) == "ring 1"
    assert frozen.classify_outputs(_row(g_enrichment=math.nan, g_off_rings=0.6)) == "off the rings"
    rows = [_row(seed=0), _row(seed=1), _row(seed=2, gateway_z=0.0, g_enrichment=0.5)]
    sentence = frozen.where_sentence(rows)
    assert "lies **gateways**" in sentence and "decode mostly **gateways**" in sentence
    split = [_row(seed=0), _row(seed=1, gateway_z=0.0)]
    assert "**nowhere distinct (the seeds disagree)**" in frozen.where_sentence(split)


def test_the_replay_crosses_the_gateways_and_keeps_the_replay_convention():
    env = md_envs.make("three_ring_medium", obs_type="state", episode_length=200)
    try:
        episodes = frozen.replay_episodes(env, seed=3, random_episodes=1, expert_episodes=2)
        again = frozen.replay_episodes(env, seed=3, random_episodes=1, expert_episodes=2)
    finally:
        env.close()
    assert len(episodes) == 3 and all(len(ep["reward"]) == 201 for ep in episodes)
    for ep in episodes:
        assert ep["is_first"][0] and not ep["is_first"][1:].any() and ep["reward"][0] == 0.0
        assert ep["is_last"][-1] and not ep["is_last"][:-1].any()
    rings = [MEDIUM.ring_of(ep["obs"][:, :2].astype(np.float64)) for ep in episodes]
    assert rings[1].max() == 2 and (rings[1] == 2).sum() > 100  # expert to ring 2, then a tour of it
    assert rings[2].max() == 3 and (rings[2] == 3).sum() > 50  # expert to ring 3, then a tour of it
    ring2 = episodes[1]["obs"][rings[1] == 2, :2]
    assert np.ptp(np.degrees(np.arctan2(ring2[:, 1], ring2[:, 0]))) > 90  # round the ring, not at a gateway
    assert all(np.array_equal(a["obs"], b["obs"]) for a, b in zip(episodes, again, strict=True))


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("frozen")
    assert main(["study", "frozen", *TINY, "--out", str(out / "a")]) == 0
    assert main(["study", "frozen", *TINY, "--out", str(out / "b")]) == 0
    return out


def test_the_command_writes_its_files_deterministically(tiny_run):
    a, b = tiny_run / "a", tiny_run / "b"
    for name in ("frozen.csv", "frozen.md", "frozen.png", "frozen.pdf", "seed0.npz"):
        assert (a / name).is_file(), name
    assert (a / "frozen.csv").read_bytes() == (b / "frozen.csv").read_bytes()
    text = (a / "frozen.md").read_text()
    assert "md-bench study frozen --level medium --seeds 0, --updates 10 --gen-steps 4" in text
    assert "Psi's maximiser over binned replay posteriors lies **" in text and "Wall time:" in text
    before = (a / "frozen.csv").read_bytes()
    assert main(["study", "frozen", *TINY, "--out", str(a), "--analyse-only"]) == 0
    assert (a / "frozen.csv").read_bytes() == before


def test_the_csv_holds_what_the_saved_arrays_give(tiny_run):
    (result,), _ = read_seeds(tiny_run / "a", [0])
    with open(tiny_run / "a" / "frozen.csv") as handle:
        (row,) = list(csv.DictReader(handle))
    assert row["frozen_ok"] == "True" and int(row["replay_rows"]) == 3 * 61
    assert result.decoded.shape == (8 * frozen.DRAWS, 2) and result.anchor_xy.shape == (8, 2)
    assert (MEDIUM.ring_of(result.anchor_xy) == 1).all()  # the anchors are ring-1 rows
    expanded = np.repeat(result.anchor_xy, frozen.DRAWS, axis=0)
    fractions = frozen.decode_fractions(result.decoded, expanded, MEDIUM)
    for key in ("ring_1", "ring_2", "ring_3", "off_rings", "median_anchor_distance"):
        assert float(row[f"g_{key}"]) == pytest.approx(fractions[key], rel=1e-5), key
    means = frozen.ring_bin_means(result.psi_map, result.xs, MEDIUM)
    for key in ("psi_ring_1", "psi_ring_2", "between_var", "ring_range"):
        assert float(row[key]) == pytest.approx(means[key], rel=1e-5, abs=1e-12), key
    assert len(result.losses["loss/world_model"]) == 10


@pytest.mark.parametrize("argv", [
    ["--level", "impossible"],
    ["--updates", "5"],
    ["--gen-steps", "0"],
    ["--seeds", "x"],
    ["--seeds=-1,"],
    ["--updates", "10001"],
    ["--anchors", "0"],
    ["--episode-steps", "5", "--random-episodes", "1", "--expert-episodes", "0"],
    ["--analyse-only"],  # nothing saved in --out
])
def test_a_mistake_is_one_line_and_exit_2(argv, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["study", "frozen", "--out", str(out), *argv])
    lines = capsys.readouterr().err.splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("md-bench: error: "), lines
    assert not out.exists()


def test_an_out_that_is_a_file_is_refused(tmp_path, capsys):
    path = tmp_path / "file"
    path.write_text("x")
    assert main(["study", "frozen", "--out", str(path)]) == 2
    assert len(capsys.readouterr().err.splitlines()) == 1


def test_too_few_ring1_rows_for_the_anchors_is_one_line(tmp_path, capsys):
    argv = [*TINY[:-1], "500", "--out", str(tmp_path / "out")]  # 183 rows cannot give 500 ring-1 anchors
    assert main(["study", "frozen", *argv]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "fewer than --anchors 500" in err[0]
    assert not (tmp_path / "out").exists()  # refused before any training or file



COMMITTED = Path(__file__).resolve().parents[2] / "results" / "three_ring" / "frozen" / "medium"


@pytest.mark.skipif(not (COMMITTED / "frozen.csv").is_file(), reason="no committed frozen results")
def test_analyse_only_rebuilds_the_committed_csv_byte_for_byte(tmp_path):
    with open(COMMITTED / "frozen.csv") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        shutil.copy(COMMITTED / f"seed{row['seed']}.npz", tmp_path)
    seeds = ",".join(row["seed"] for row in rows) + ","
    argv = ["study", "frozen", "--level", rows[0]["level"], "--seeds", seeds, "--updates", rows[0]["updates"],
            "--gen-steps", rows[0]["gen_steps"], "--out", str(tmp_path), "--analyse-only"]
    assert main(argv) == 0
    assert (tmp_path / "frozen.csv").read_bytes() == (COMMITTED / "frozen.csv").read_bytes()
    assert "lies **" in (COMMITTED / "frozen.md").read_text()
