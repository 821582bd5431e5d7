import json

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


def _disk(directory, capacity=20, streams=2, slack=0):
    return Replay(capacity, streams, (2,), np.float32, (1,), np.float32, seed=3, store="disk",
                  directory=directory, slack=slack)


def test_disk_store_samples_like_the_memory_store(tmp_path):
    memory, disk = _replay(capacity=20), _disk(tmp_path, slack=5)
    for replay in (memory, disk):
        _fill(replay, 0, 0, 27)  # wraps: 10 rows kept per stream
        _fill(replay, 1, 0, 7)
    assert len(disk) == len(memory) == 17
    got, expected = disk.sample(64, 4), memory.sample(64, 4)
    for key in expected:
        np.testing.assert_array_equal(got[key], expected[key])


def test_disk_store_round_trips_through_a_checkpoint_without_copying(tmp_path):
    replay = _disk(tmp_path / "replay", slack=6)
    _fill(replay, 0, 0, 23)
    _fill(replay, 1, 0, 9)
    replay.flush(tmp_path / "replay")
    state = replay.state_dict()
    expected = replay.sample(32, 4)
    _fill(replay, 0, 23, 6)  # after the checkpoint, within the slack: overwrites only evicted rows
    del replay

    assert not list((tmp_path / "replay").glob("*.npz")), "the disk store writes no chunk copies"
    assert len(json.dumps(state)) < 10_000, "the checkpoint holds counters and the RNG, not rows"
    restored = _disk(tmp_path / "replay", slack=6)
    restored.restore(tmp_path / "replay", state)
    assert restored.counts.tolist() == [23, 9] and restored.floor.tolist() == [13, 0]
    got = restored.sample(32, 4)
    for key in expected:
        np.testing.assert_array_equal(got[key], expected[key])


def test_disk_store_leaves_out_rows_overwritten_after_the_checkpoint(tmp_path):
    replay = _disk(tmp_path, streams=1, capacity=10, slack=2)  # 12 physical rows
    _fill(replay, 0, 0, 15)
    replay.flush(tmp_path)
    state = replay.state_dict()  # holds logical rows 5..14
    _fill(replay, 0, 15, 5)  # rows 15..19 overwrite positions of logical 3..7: rows 5, 6, 7 are lost
    restored = _disk(tmp_path, streams=1, capacity=10, slack=2)
    restored.restore(tmp_path, state)
    assert restored.floor.tolist() == [8] and len(restored) == 7
    t = restored.sample(500, 3)["obs"][..., 0]
    assert t.min() == 8 and t.max() == 14 and (np.diff(t, axis=1) == 1).all()


def _probe_cfg(*extra):
    from md_bench.config import apply_overrides
    from md_bench.training import make_config

    return apply_overrides(
        make_config("probe", "tiny", "three_ring"),
        ["run.steps=1200", "env.obs=state", "run.prefill=100", "run.train_ratio=16", "run.eval_every=600",
         "run.eval_episodes=1", "run.checkpoint_every=500", "run.log_every=5", "run.tensorboard=false",
         "run.progress=false", "replay.batch_size=4", "replay.batch_length=8", "replay.capacity=700", *extra],
    )


def test_the_loop_resumes_a_disk_store_without_copying_it(tmp_path, monkeypatch):
    from md_bench import agents
    from md_bench.training import train
    from md_bench.training.run_dir import RunDir
    from tests.training.probe_agent import ProbeAgent, ProbeConfig

    real_get = agents.get
    monkeypatch.setattr(agents, "get", lambda a: (ProbeAgent, ProbeConfig) if a == "probe" else real_get(a))
    train(_probe_cfg(), tmp_path / "memory")
    train(_probe_cfg("replay.store=disk"), tmp_path / "disk")
    monkeypatch.setenv("PROBE_CRASH_AT_UPDATE", "500")  # past the checkpoint at 1000 env steps (450 updates)
    with pytest.raises(SystemExit):
        train(_probe_cfg("replay.store=disk"), tmp_path / "crashed")
    monkeypatch.delenv("PROBE_CRASH_AT_UPDATE")
    resumed = train(_probe_cfg("replay.store=disk"), tmp_path / "crashed")
    assert resumed.resumed_from == 1000 and RunDir(tmp_path / "crashed").read_meta()["updates"] == 550

    def final(name):
        return json.loads((tmp_path / name / "checkpoint" / "state.json").read_text())["replay"]

    assert final("memory")["counts"] == final("disk")["counts"] == [1202]  # 1200 steps + 2 reset rows
    for name in ("disk", "crashed"):
        files = {p.name for p in (tmp_path / name / "checkpoint").iterdir()}
        assert files == {"agent.pt", "rng.pt", "state.json"}
        assert sum(p.stat().st_size for p in (tmp_path / name / "checkpoint").iterdir()) < 100_000
        assert not list((tmp_path / name / "replay").glob("*.npz"))
    # the same rows, read through either store, give the same batches for the same RNG state
    memory = Replay(700, 1, (4,), np.float32, (2,), np.float32)
    disk = Replay(700, 1, (4,), np.float32, (2,), np.float32, store="disk",
                  directory=tmp_path / "disk" / "replay", slack=2 * 501 + 1)
    memory.restore(tmp_path / "memory" / "replay", final("memory"))
    disk.restore(tmp_path / "disk" / "replay", final("disk"))
    a, b = memory.sample(16, 8), disk.sample(16, 8)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
