"""rliable aggregates: our wrappers equal rliable called directly; score matrices and normalisation."""

import numpy as np
import pytest

from md_bench.analysis.aggregates import (
    aggregate_metrics,
    improvement_pairs,
    interval_estimates,
    performance_profiles,
    probability_of_improvement,
    read_norm_table,
    score_matrices,
)
from md_bench.errors import UserError


def test_rliable_imports():
    # rliable 1.2.0 -> arch 7.2.0, which fails to import on pandas 3 (pinned below 3 in pyproject).
    import rliable.library
    import rliable.metrics

    assert callable(rliable.library.get_interval_estimates) and callable(rliable.metrics.aggregate_iqm)


@pytest.fixture
def matrices():
    rng = np.random.default_rng(3)
    return {"dreamerv3": rng.uniform(0.5, 1.0, size=(5, 4)), "md_h15": rng.uniform(0.6, 1.1, size=(3, 4))}


def test_aggregate_metrics_hand_computed():
    scores = np.array([[0.0, 1.0], [2.0, 3.0]])  # runs x tasks; pooled values 0, 1, 2, 3
    median, iqm, mean, gap = aggregate_metrics(scores)
    assert mean == 1.5 and iqm == 1.5  # IQM keeps the middle 50%: 1 and 2
    assert median == 1.5  # median over tasks of the per-task means (1, 2)
    assert gap == pytest.approx(0.25)  # mean of max(1 - x, 0): (1 + 0 + 0 + 0) / 4


def test_interval_estimates_equal_rliable_called_directly(matrices):
    from rliable import library, metrics

    points, cis = interval_estimates(matrices, reps=40, seed=7)

    def direct_func(x):
        return np.array(
            [
                metrics.aggregate_median(x),
                metrics.aggregate_iqm(x),
                metrics.aggregate_mean(x),
                metrics.aggregate_optimality_gap(x),
            ]
        )

    np.random.seed(7)  # rliable 1.2.0 resamples with the global generator (it ignores random_state)
    want_points, want_cis = library.get_interval_estimates(matrices, direct_func, reps=40)
    for m in matrices:
        np.testing.assert_array_equal(points[m], want_points[m])
        np.testing.assert_array_equal(cis[m], want_cis[m])
        assert cis[m].shape == (2, 4) and np.all(cis[m][0] <= points[m] + 1e-12)


def test_profiles_and_improvement_equal_rliable_called_directly(matrices):
    from rliable import library, metrics

    taus = np.linspace(0, 1.2, 13)
    prof, prof_ci = performance_profiles(matrices, taus, reps=30, seed=1)
    np.random.seed(1)
    want, want_ci = library.create_performance_profile(matrices, taus, reps=30)
    for m in matrices:
        np.testing.assert_array_equal(prof[m], want[m])
        np.testing.assert_array_equal(prof_ci[m], want_ci[m])
    # The point estimate is the plain score distribution: fraction of all runs x tasks above tau.
    np.testing.assert_allclose(prof["md_h15"], [(matrices["md_h15"] > t).mean() for t in taus])
    pairs = improvement_pairs(list(matrices))
    assert pairs == [("md_h15", "dreamerv3")]
    poi, poi_ci = probability_of_improvement(matrices, pairs, reps=30, seed=2)
    np.random.seed(2)
    want, want_ci = library.get_interval_estimates(
        {"md_h15,dreamerv3": [matrices["md_h15"], matrices["dreamerv3"]]},
        metrics.probability_of_improvement,
        reps=30,
    )
    np.testing.assert_array_equal(poi["md_h15,dreamerv3"], want["md_h15,dreamerv3"])
    np.testing.assert_array_equal(poi_ci["md_h15,dreamerv3"], want_ci["md_h15,dreamerv3"])


def test_bootstrap_is_reproducible_and_leaves_the_global_generator_alone(matrices):
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    a = interval_estimates(matrices, reps=30, seed=5)[1]["md_h15"]
    np.testing.assert_array_equal(np.random.get_state()[1], before)
    b = interval_estimates(matrices, reps=30, seed=5)[1]["md_h15"]
    c = interval_estimates(matrices, reps=30, seed=6)[1]["md_h15"]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_probability_of_improvement_hand_computed():
    # Task 1: every x beats every y (1.0); task 2: x = [1, 3] vs y = [2, 2] -> 2 of 4 pairs (0.5). Mean 0.75.
    x = np.array([[5.0, 1.0], [6.0, 3.0]])
    y = np.array([[1.0, 2.0], [2.0, 2.0]])
    poi, _ = probability_of_improvement({"md": x, "b": y}, [("md", "b")], reps=5)
    assert float(np.ravel(poi["md,b"])[0]) == 0.75


def test_score_matrices_normalise_and_equalise_seed_counts(make_tidy):
    # Final window 0: last returns. Reference max 200 on t1 and 50 on t2.
    curves = make_tidy(
        {
            ("a", "t1", 0): ([0], [100.0]),
            ("a", "t1", 1): ([0], [200.0]),
            ("a", "t1", 2): ([0], [50.0]),
            ("a", "t2", 0): ([0], [25.0]),
            ("a", "t2", 1): ([0], [50.0]),
            ("b", "t1", 0): ([0], [0.0]),
            ("b", "t2", 0): ([0], [10.0]),
            ("b", "t3", 0): ([0], [1.0]),
        }
    )
    mats, tasks, notes = score_matrices(curves, 0.0, ref_max={"t1": 200.0, "t2": 50.0, "t3": 1.0})
    assert tasks == ["t1", "t2"]  # a has no t3
    np.testing.assert_allclose(mats["a"], [[0.5, 0.5], [1.0, 1.0]])  # seed 2 of t1 dropped: 2 runs per task
    np.testing.assert_allclose(mats["b"], [[0.0, 0.2]])
    assert (
        "a: rliable needs the same number of runs on every task, so the first 2 seeds (by seed number) "
        "are used on t1 (3)" in notes
    )
    assert any("leave out tasks that lack a normaliser or a method: t3" in n for n in notes)
    mats, _, _ = score_matrices(curves, 0.0, minmax={"t1": (0.0, 100.0), "t2": (10.0, 60.0)})
    np.testing.assert_allclose(mats["a"], [[1.0, 0.3], [2.0, 0.8]])


def test_norm_table_errors(tmp_path):
    path = tmp_path / "n.csv"
    path.write_text("task,min,max\ndmc_walker_walk,0,1000\n")
    assert read_norm_table(path) == {"walker_walk": (0.0, 1000.0)}
    path.write_text("task,lo,hi\nt,0,1\n")
    with pytest.raises(UserError, match="missing column"):
        read_norm_table(path)
    path.write_text("task,min,max\nt,5,1\n")
    with pytest.raises(UserError, match="line 2: max must be greater than min"):
        read_norm_table(path)
