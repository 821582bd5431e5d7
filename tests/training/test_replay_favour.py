"""The replay's favoured sampling (the oracle arms' gateway windows): what it draws and what it keeps."""

import numpy as np
import pytest

from md_bench.training.replay import Replay, read_rows


def _row(t):
    return {"obs": np.array([t, 0.0], np.float32), "action": np.zeros(1, np.float32), "reward": 0.0,
            "is_first": t == 0, "is_last": False, "is_terminal": False}


def _replay(rows=100, capacity=1000):
    replay = Replay(capacity, 1, (2,), np.float32, (1,), np.float32, seed=5)
    for t in range(rows):
        replay.add(0, _row(t))
    return replay


def test_favoured_windows_contain_a_flagged_row_and_the_rest_stay_uniform():
    replay = _replay()
    replay.favour(lambda obs: obs[:, 0] == 50, fraction=0.5)  # one flagged row, at t = 50
    batch = replay.sample(40, 8)
    t = batch["obs"][..., 0]
    assert (np.diff(t, axis=1) == 1).all(), "favoured windows are still contiguous"
    has = (t == 50).any(axis=1)
    assert has[:20].all(), "the first half of the batch is drawn around the flagged row"
    assert set(t[:20, 0].astype(int)) <= set(range(43, 51)), "every start whose window holds row 50"
    assert has[20:].mean() < 0.5, "the other windows are uniform (8 of 93 starts hold row 50)"


def test_without_flagged_rows_sampling_is_the_uniform_one():
    a, b = _replay(), _replay()
    a.favour(lambda obs: obs[:, 0] < 0, fraction=0.5)
    np.testing.assert_array_equal(a.sample(16, 8)["obs"], b.sample(16, 8)["obs"])


def test_flags_follow_eviction_and_are_recomputed_on_restore(tmp_path):
    replay = _replay(rows=30, capacity=20)  # rows 10..29 held
    replay.favour(lambda obs: obs[:, 0] % 10 == 5, fraction=1.0)
    assert sorted(np.flatnonzero(replay.flags[0])) == sorted([15 % 20, 25 % 20])
    replay.flush(tmp_path)
    state = replay.state_dict()
    fresh = Replay(20, 1, (2,), np.float32, (1,), np.float32, seed=5)
    fresh.favour(lambda obs: obs[:, 0] % 10 == 5, fraction=1.0)
    fresh.restore(tmp_path, state)
    np.testing.assert_array_equal(fresh.flags, replay.flags)
    starts = fresh.sample(50, 4)["obs"][:, :, 0]
    assert ((starts == 15) | (starts == 25)).any(axis=1).all()


def test_fraction_outside_unit_interval_is_refused():
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        _replay().favour(lambda obs: obs[:, 0] > 0, fraction=1.5)


def test_read_rows_stops_at_the_checkpoint_counts(tmp_path):
    replay = _replay(rows=12)
    replay.flush(tmp_path)
    for t in range(12, 20):
        replay.add(0, _row(t))
    replay.flush(tmp_path)  # a second chunk, written "after the checkpoint"
    rows = read_rows(tmp_path, [15])[0]
    np.testing.assert_array_equal(rows["obs"][:, 0], np.arange(15))
    assert list(tmp_path.glob("stream0-*.npz")), "nothing is deleted or trimmed"
    assert len(list(tmp_path.glob("stream0-*.npz"))) == 2
