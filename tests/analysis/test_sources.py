"""Several SOURCEs as one set of methods; per-episode bins, completeness tolerance, labels, curve choice."""

import argparse
import json

import numpy as np
import pandas as pd
import pytest

from md_bench.analysis.align import bin_points
from md_bench.analysis.commands import register
from md_bench.analysis.labels import Label
from md_bench.analysis.sources import load_curves, load_sources
from md_bench.errors import UserError


def run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="md-bench")
    register(parser.add_subparsers(required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def one_line(excinfo) -> str:
    msg = str(excinfo.value)
    assert "\n" not in msg
    return msg


def record(task, seed, xs, ys, method="dreamerv3"):
    return {"task": f"dmc_{task}", "method": method, "seed": seed, "xs": list(xs), "ys": list(ys)}


def test_per_episode_points_are_binned_into_windows_ending_at_multiples_of_the_bin(tmp_path, make_scores):
    # Windows (0, 10k], (10k, 20k], (20k, 30k]: steps 2k, 4k, 8k, 10k -> mean of 1, 2, 3, 4 = 2.5 at 10k;
    # 12k -> 5 at 20k; 25k -> 6 at 30k. A point exactly on 10k belongs to the window that ends there.
    path = make_scores(
        tmp_path / "s.json", [record("walker_walk", 0, [2e3, 4e3, 8e3, 10e3, 12e3, 25e3], [1, 2, 3, 4, 5, 6])]
    )
    src = load_curves(str(path))
    assert src.curves["step"].tolist() == [10e3, 20e3, 30e3]
    assert src.curves["return"].tolist() == [2.5, 5.0, 6.0]
    assert "binned into 10k-env-step windows" in src.curve_text
    assert "DreamerV3 scores file (training episodes" in src.curve_text
    assert "irregular points, 6 in all" in src.curve_text
    unbinned = load_curves(str(path), bin_steps=0)
    assert unbinned.curves["step"].tolist() == [2e3, 4e3, 8e3, 10e3, 12e3, 25e3]
    assert "not binned (--bin 0)" in unbinned.curve_text


def test_binning_the_published_layout_clusters_of_eight_episodes(make_tidy):
    # DreamerV3's DMC file: 8 parallel episodes end 2 env steps apart every ~8k steps. The clusters at
    # 40,066-40,080 and 48,082-48,096 both fall in (40k, 50k], so that bin averages 16 episodes.
    steps = [c + 2 * i for c in (8002, 16018, 24034, 32050, 40066, 48082) for i in range(8)]
    returns = [float(j // 8) for j in range(len(steps))]  # cluster k returns k
    binned = bin_points(make_tidy({("dreamerv3", "t", 0): (steps, returns)}), 10_000)
    assert binned["step"].tolist() == [10e3, 20e3, 30e3, 40e3, 50e3]
    assert binned["return"].tolist() == [0.0, 1.0, 2.0, 3.0, 4.5]  # (4 + 5) / 2 in the last bin


def test_completeness_tolerance_of_file_sources(tmp_path, make_scores):
    # Longest seed ends at 1,000,000: the tolerance is max(1% of it, one 10k bin) = 10,000 steps.
    # Seed 1 ends 6,016 short (complete, like the published 993,984 vs 998,768); seed 2 ends 10,000 short
    # (complete, on the edge); seed 3 ends 15,000 short (partial).
    ends = {0: 1_000_000, 1: 993_984, 2: 990_000, 3: 985_000}
    recs = [record("walker_walk", s, np.linspace(1000, e, 50), np.ones(50)) for s, e in ends.items()]
    src = load_curves(str(make_scores(tmp_path / "s.json", recs)))
    assert sorted(set(src.curves["seed"])) == ["0", "1", "2"]
    note = next(n for n in src.notes if "excluded" in n)
    assert "dreamerv3/walker_walk/seed 3 (ends at 985000)" in note and "seed 2" not in note
    # Unbinned, the tolerance is max(1%, the median logged spacing, (1M - 1k) / 49 = 20.4k): all complete.
    assert sorted(set(load_curves(str(tmp_path / "s.json"), bin_steps=0).curves["seed"])) == [
        "0",
        "1",
        "2",
        "3",
    ]
    assert sorted(set(load_curves(str(tmp_path / "s.json"), include_partial=True).curves["seed"])) == [
        "0",
        "1",
        "2",
        "3",
    ]


@pytest.fixture
def runs_and_published(tmp_path, make_run, make_scores):
    """md_h15 runs (eval 2x the training episodes' returns) and a published dreamerv3 scores file."""
    root = tmp_path / "runs"
    steps = list(range(0, 100_001, 10_000))
    for seed in (0, 1):
        run = make_run(root, "md_h15", "walker_walk", seed, steps, [2 * s / 1000 for s in steps])
        pd.DataFrame({"step": steps, "return": [s / 1000 for s in steps], "length": 500}).to_csv(
            run / "scores.csv", index=False
        )
    xs = list(range(10_000, 100_001, 10_000))
    recs = [record("walker_walk", s, xs, [x / 2000 for x in xs]) for s in (0, 1, 2)]
    return root, make_scores(tmp_path / "published.json.gz", recs)


def test_sources_merge_and_runs_default_to_training_episodes_beside_a_scores_file(runs_and_published):
    root, published = runs_and_published
    src = load_sources([str(root), str(published)])
    assert src.methods() == ["dreamerv3", "md_h15"]
    assert src.origin == {"md_h15": str(root), "dreamerv3": str(published)}
    md = src.curves[src.curves["algo"] == "md_h15"]
    assert md.loc[md["step"] == 100_000, "return"].tolist() == [100.0, 100.0]  # scores.csv, not eval's 200
    assert any(
        "scores.csv (training episodes, sampled policy) of each run (--curve train)" in n for n in src.notes
    )
    alone = load_sources([str(root)])  # no scores file: the evaluation curve
    assert alone.curves.loc[alone.curves["step"] == 100_000, "return"].tolist() == [200.0, 200.0]
    assert any("eval.csv (evaluation episodes, mode policy)" in n for n in alone.notes)
    forced = load_sources([str(root), str(published)], curve="eval")
    assert forced.curves.loc[forced.curves["algo"] == "md_h15", "return"].max() == 200.0


def test_run_json_curve_record_goes_into_the_footer(tmp_path, make_run):
    run = make_run(tmp_path, "plan2explore", "t", 0, [0, 10], [1, 2])
    meta = json.loads((run / "run.json").read_text())
    meta["curves"] = {
        "eval.csv": {"curve": "evaluation", "policy": "task"},
        "scores.csv": {"curve": "training", "policy": "explorer"},
    }
    (run / "run.json").write_text(json.dumps(meta))
    assert (
        "eval.csv (evaluation episodes, task policy, as run.json records)"
        in load_curves(str(tmp_path)).curve_text
    )
    text = load_curves(str(tmp_path), curve="train").curve_text
    assert "scores.csv (training episodes, explorer policy, as run.json records)" in text


def test_a_method_in_two_sources_is_one_line_naming_both_and_the_fix(tmp_path, make_run, make_scores):
    root = tmp_path / "runs"
    make_run(root, "dreamerv3", "walker_walk", 0, [0, 10_000], [0, 1])
    published = make_scores(tmp_path / "p.json", [record("walker_walk", 0, [10_000], [1.0])])
    with pytest.raises(UserError) as e:
        load_sources([str(root), str(published)])
    assert one_line(e) == (
        f"method 'dreamerv3' is in two sources, {root} and {published}; give one of them another name "
        "with --label 1:dreamerv3=NEW or --label 2:dreamerv3=NEW (N = the SOURCE's position)"
    )
    src = load_sources([str(root), str(published)], [Label.parse("2:dreamerv3=DreamerV3 (published)")])
    assert src.methods() == ["dreamerv3", "DreamerV3 (published)"]
    assert src.origin["DreamerV3 (published)"] == str(published)


def test_labels_parse_rename_and_fail_in_one_line(tmp_path, make_scores):
    assert Label.parse("md_h15=MD (ours)") == Label("md_h15", "MD (ours)", None)
    assert Label.parse("2:dreamerv3=V3") == Label("dreamerv3", "V3", 2)
    with pytest.raises(ValueError, match="expected OLD=NEW or N:OLD=NEW"):
        Label.parse("no-equals")
    path = make_scores(
        tmp_path / "s.json",
        [record("walker_walk", 0, [10], [1.0]), record("walker_walk", 0, [10], [2.0], method="md_h15")],
    )
    src = load_sources([str(path)], [Label.parse("md_h15=MD (ours)")])
    assert src.names("md_h15") == "MD (ours)" and src.names("dreamerv3") == "Dreamer V3"
    assert set(src.curves["algo"]) == {"dreamerv3", "md_h15"}  # display names do not change the ids
    for bad, message in (
        (
            "nope=X",
            "--label nope=X: 'nope' is not a method of the sources (methods: dreamerv3 (Dreamer V3), md_h15",
        ),
        ("3:md_h15=X", "--label 3:md_h15=X: there are only 1 SOURCEs (N counts them from 1)"),
        (
            "1:md_h5=X",
            f"--label 1:md_h5=X: SOURCE 1 ({path}) has no method 'md_h5' (it has: dreamerv3, md_h15)",
        ),
        ("md_h15=Dreamer V3", "methods 'dreamerv3' and 'md_h15' would both be shown as 'Dreamer V3'"),
    ):
        with pytest.raises(UserError) as e:
            load_sources([str(path)], [Label.parse(bad)])
        assert one_line(e).startswith(message)


def test_tables_with_two_sources_labels_and_export(runs_and_published, tmp_path, capsys):
    root, published = runs_and_published
    out, export = tmp_path / "t", tmp_path / "merged.csv"
    argv = ["tables", str(root), str(published), "--out", str(out), "--thresholds", "90", "--reps", "0"]
    argv += ["--label", "md_h15=MD (ours)", "--export", str(export), "--final-window", "0"]
    assert run_cli(argv) == 0
    printed = capsys.readouterr().out
    # Training curves: md_h15 = step / 1000 (100 at 100k), published dreamerv3 = step / 2000 (50 at 100k).
    assert "| Task | Dreamer V3 | MD (ours) |" in printed
    assert "| Walker Walk | <u>50.0 ± 0.0</u> | **100.0 ± 0.0** |" in printed
    # 90% of the reference's 50 = 45: dreamerv3 at 90k, md_h15 (reaches 45 at 45k) at the 50k grid point.
    assert "| Walker Walk | <u>90.0k</u> | **50.0k** |" in printed
    assert "| Walker Walk | 1.80x |" in printed
    assert "Dreamer V3 10k; MD (ours) 10k; up to 100k env steps." in printed
    merged = pd.read_csv(export)
    assert list(merged.columns) == ["algo", "task", "seed", "step", "return"]
    assert merged.groupby("algo")["seed"].nunique().to_dict() == {"dreamerv3": 3, "md_h15": 2}
    assert merged[(merged.algo == "dreamerv3") & (merged.step == 100_000)]["return"].tolist() == [50.0] * 3
    assert "| Walker Walk | <u>90.0k</u> | **50.0k** |" in (out / "threshold_90.md").read_text()


def test_paper_beside_curves_prints_both_and_keeps_the_printed_average(runs_and_published, tmp_path, capsys):
    _, published = runs_and_published
    argv = ["tables", "paper", str(published), "--out", str(tmp_path / "t"), "--thresholds", "90"]
    argv += ["--label", "2:dreamerv3=V3 published", "--reps", "0"]
    assert run_cli(argv) == 0
    printed = capsys.readouterr().out
    assert "| Task | Dreamer V2 | Dreamer V3 | Mind Dreamer 10 Horizon | Mind Dreamer 15 Horizon |" in printed
    assert "| Walker Walk | 906.6 ± 22.2 | **974.6 ± 0.0** |" in printed
    printed_avg = "| 668.3 | 780.3 | <u>820.5</u> | **831.1** | 801.2 | 720.7 | - |"
    assert f"| **AVG. Score (paper, as printed)** {printed_avg}" in printed
    # Recomputed over the 1 task every column has (Walker Walk); the curve's final return is the mean of
    # its last 10% of steps, 90k and 100k: (45 + 50) / 2 = 47.5.
    assert "| **AVG. Score** | 906.6 | **974.6** | 963.1 | 941.4 | <u>964.6</u> | 956.4 | 47.5 |" in printed
    # The default reference follows the rename (the only dreamerv3 with curves).
    assert "Env steps (k) to reach 90% of V3 published's maximum return" in printed
    with pytest.raises(
        UserError, match="--reference 'dreamerv3' comes from paper, which has no learning curves"
    ):
        run_cli(argv + ["--reference", "dreamerv3"])


def test_out_on_an_existing_file_and_export_on_a_directory_are_one_line(tmp_path, runs_and_published):
    root, published = runs_and_published
    file = tmp_path / "taken"
    file.write_text("x")
    for cmd in ("tables", "plots"):
        with pytest.raises(UserError) as e:
            run_cli([cmd, str(root), "--out", str(file)])
        assert (
            one_line(e) == f"{file}: --out is an existing file; give a directory (it is created if missing)"
        )
    with pytest.raises(UserError, match="--export is a directory; give a file name"):
        run_cli(
            ["tables", str(root), str(published), "--out", str(tmp_path / "o"), "--export", str(tmp_path)]
        )
    with pytest.raises(UserError) as e:
        run_cli(["tables", str(root), "--out", str(tmp_path / "o")])
    assert one_line(e).startswith("no dreamerv3 among the methods (md_h15) to define the thresholds")


def test_tasks_and_max_steps_cut_every_curve_source_before_completeness(tmp_path, make_run, make_scores):
    """A published curve that runs to 100k, cut at 50k, is complete beside 50k runs; other tasks go."""
    root = tmp_path / "runs"
    steps = list(range(0, 50_001, 10_000))
    for seed in (0, 1):
        make_run(root, "md", "cup_catch", seed, steps, [s / 100 for s in steps])
    xs = list(range(10_000, 100_001, 10_000))
    recs = [record(t, s, xs, [x / 200 for x in xs]) for t in ("cup_catch", "walker_walk") for s in (0, 1)]
    published = make_scores(tmp_path / "published.json.gz", recs)
    src = load_sources([str(root), str(published)], curve="eval", tasks=("cup_catch",), max_steps=50_000)
    assert set(src.curves["task"]) == {"cup_catch"}
    assert src.curves["step"].max() == 50_000
    assert src.budgets == {"cup_catch": 50_000}
    published_rows = src.curves[src.curves["algo"] == "dreamerv3"]
    assert sorted(published_rows["seed"].astype(int).unique()) == [0, 1]  # both seeds complete at 50k
    out = tmp_path / "tables"
    assert run_cli(["tables", str(root), str(published), "--curve", "eval", "--tasks", "dmc-proprio-cpu",
                    "--max-steps", "50k", "--out", str(out), "--export", str(tmp_path / "merged.csv")]) == 0
    merged = pd.read_csv(tmp_path / "merged.csv")
    assert set(merged["task"]) == {"cup_catch"} and merged["step"].max() == 50_000


def test_tasks_no_source_has_are_one_line_or_a_note(tmp_path, make_scores):
    published = make_scores(tmp_path / "p.json", [record("cup_catch", 0, [10e3, 20e3], [1, 2])])
    with pytest.raises(UserError) as excinfo:
        load_sources([str(published)], tasks=("finger_spinn",))
    assert "no curve SOURCE has finger_spinn; they have: cup_catch" in one_line(excinfo)
    src = load_sources([str(published)], tasks=("cup_catch", "finger_spin"))  # a suite partly trained
    assert set(src.curves["task"]) == {"cup_catch"}
    assert any("keeps tasks cup_catch; no SOURCE has finger_spin" in n for n in src.notes)
