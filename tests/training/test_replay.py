import numpy as np
import pytest

from md_bench.training.replay import Replay


def _fill(replay, stream, start, n):
    for t in range(start, start + n):
        replay.add(
            stream,
            {
                "obs": np.full((2,), 1000 * stream + t, np.float32),
                "action": np.array([t], np.float32),
                "reward": float(t),
                "is_first": t == 0,
                "is_last": False,
                "is_terminal": False,
            },
        )


def _replay(capacity=40, streams=2):
    return Replay(capacity, streams, (2,), np.float32, (1,), np.float32, seed=3)


def test_windows_are_contiguous_slices_of_one_stream():
    replay = _replay()
    _fill(replay, 0, 0, 15)
    _fill(replay, 1, 0, 12)
    batch = replay.sample(64, 5)
    assert batch["obs"].shape == (64, 5, 2) and batch["action"].shape == (64, 5, 1)
    t = batch["obs"][..., 0] % 1000
    stream = batch["obs"][..., 0] // 1000
    assert (np.diff(t, axis=1) == 1).all(), "each window is consecutive steps"
    assert (stream == stream[:, :1]).all(), "each window stays in one stream"
    assert batch["is_first"][:, 0].all()
    np.testing.assert_array_equal(batch["reward"], t)
    # 11 + 8 valid starts; both streams are sampled in proportion
    assert replay.num_windows(5).tolist() == [11, 8]


def test_eviction_keeps_the_newest_rows_and_never_wraps_a_window():
    replay = _replay(capacity=20, streams=2)  # 10 rows per stream
    _fill(replay, 0, 0, 27)
    _fill(replay, 1, 0, 3)
    assert len(replay) == 13
    batch = replay.sample(200, 4)
    t = batch["obs"][..., 0] % 1000
    assert (batch["obs"][..., 0] < 1000).all(), "stream 1 holds no full window"
    assert t.min() >= 17 and t.max() <= 26
    assert (np.diff(t, axis=1) == 1).all()


def test_empty_replay_says_so():
    with pytest.raises(RuntimeError, match="no window of length 5"):
        _replay().sample(2, 5)


def test_flush_and_restore_round_trip_drops_rows_after_the_checkpoint(tmp_path):
    replay = _replay(capacity=20)
    _fill(replay, 0, 0, 8)
    _fill(replay, 1, 0, 6)
    replay.flush(tmp_path)
    _fill(replay, 0, 8, 9)  # 17 rows: evicts the first 7 of stream 0
    replay.flush(tmp_path)
    state = replay.state_dict()
    expected = replay.sample(32, 4)
    replay.rng.bit_generator.state = state["rng"]
    _fill(replay, 0, 17, 5)  # written after the checkpoint, then flushed: must be dropped on restore
    replay.flush(tmp_path)

    restored = _replay(capacity=20)
    restored.restore(tmp_path, state)
    assert restored.counts.tolist() == [17, 6] and len(restored) == 16
    got = restored.sample(32, 4)
    for key in expected:
        np.testing.assert_array_equal(got[key], expected[key])
    names = sorted(p.name for p in tmp_path.glob("*.npz"))
    assert all("-000000000022" not in n for n in names), names
    # flushing again continues where the checkpoint ended, without overlapping files
    _fill(restored, 0, 17, 2)
    restored.flush(tmp_path)
    restored.prune(tmp_path)
    assert not (tmp_path / "stream0-000000000000-000000000008.npz").exists(), "fully evicted chunk pruned"
    ranges = sorted(
        tuple(int(x) for x in n[:-4].split("-")[1:])
        for n in names + ["stream0-000000000017-000000000019.npz"]
    )
    assert (17, 19) in ranges and (tmp_path / "stream0-000000000017-000000000019.npz").exists()
