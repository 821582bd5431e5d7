"""benchmarks/profile_run.py and benchmarks/gpu_check.py: the timer's arithmetic and the printed tables."""

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


def _load(name):
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


profile_run = _load("profile_run")


class _Clock:
    """A perf_counter that only moves when a test says so."""

    def __init__(self):
        self.now = 0.0

    def perf_counter(self):
        return self.now


@pytest.fixture
def clock(monkeypatch):
    fake = _Clock()
    monkeypatch.setattr(profile_run, "time", fake)
    return fake


def test_nested_calls_are_charged_to_the_innermost_and_absorbing_calls_keep_all(clock):
    timer = profile_run.Timer()

    def work(seconds, then=None):
        def fn():
            clock.now += seconds
            if then is not None:
                then()
            clock.now += seconds
        return fn

    inner = timer.wrap(work(1.0), "inner")  # 2 s of its own
    outer = timer.wrap(work(3.0, inner), "outer")  # 6 s of its own around inner's 2
    absorbing = timer.wrap(work(0.5, outer), "absorbing", absorb=True)  # 1 + 6 + 2 s, all its own
    timer.enter("prefill")
    outer()
    timer.enter("train")
    absorbing()
    inner()
    clock.now += 4.0  # unwrapped time: "other"
    timer.marks["end"] = clock.now
    table = timer.table()
    assert table["setup"] == {profile_run.SETUP: 0.0}
    assert table["prefill"] == {"outer": 6.0, "inner": 2.0, profile_run.OTHER: 0.0}
    assert table["train"] == {"absorbing": 9.0, "inner": 2.0, profile_run.OTHER: 4.0}
    assert timer.calls == {"inner": 2, "outer": 1, "absorbing": 1}


def test_phases_only_move_forward_and_each_sums_to_its_length(clock):
    timer = profile_run.Timer()
    clock.now = 2.0
    timer.enter("prefill")
    timer.wrap(lambda: setattr(clock, "now", clock.now + 3.0), "row")()
    clock.now = 7.0
    timer.enter("train")
    clock.now = 8.0
    timer.enter("prefill")  # ignored: the run is past its prefill
    clock.now = 10.0
    timer.marks["end"] = clock.now
    table = timer.table()
    assert table["setup"] == {profile_run.SETUP: 2.0}
    assert table["prefill"] == {"row": 3.0, profile_run.OTHER: 2.0}
    assert table["train"] == {profile_run.OTHER: 3.0}


def _env():
    return dict(os.environ, OMP_NUM_THREADS="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))


def _table_rows(text, names):
    """{row name: [numbers]} of the printed table's rows named in ``names``."""
    rows = {}
    for line in text.splitlines():
        for name in names:
            if line.startswith(name + " "):
                rest = line[len(name):]
                rows[name] = [None if cell == "-" else float(cell) for cell in rest.split()]
    return rows


def test_profile_of_a_short_state_run_adds_up(tmp_path):
    # 200 env steps of state-obs Three-Ring at action repeat 1, prefill 100, ratio 16, batch 4 x 16:
    # updates owed = (200 - 100) * 16 // (4 * 16) = 25
    cmd = [sys.executable, str(BENCHMARKS / "profile_run.py"), "default", "--steps", "200", "--threads", "1",
           "--set", "env.obs=state", "run.prefill=100", "run.train_ratio=16", "replay.batch_size=4",
           "replay.batch_length=16", "--json", str(tmp_path / "p.json")]
    out = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=600)
    assert out.returncode == 0, out.stderr
    text = out.stdout
    # one evaluation episode at the end: Three-Ring episodes are 500 steps and never terminate
    assert "200 env steps (200 policy steps, prefill 100), 25 updates, 1 evaluation(s) (500 policy steps)" \
        in text
    assert "1 torch thread(s)" in text
    shown = [name for name in profile_run.ROWS if name != profile_run.P2E_ENSEMBLE]  # MD has no ensemble
    names = [*shown, "total", "env steps/s"]
    rows = _table_rows(text, [*names, profile_run.P2E_ENSEMBLE])
    assert set(rows) == set(names)
    whole = {name: rows[name][:2] for name in shown}
    total_s = rows["total"][0]
    assert sum(pct for _, pct in whole.values()) == pytest.approx(100.0, abs=1.0)
    assert sum(s for s, _ in whole.values()) == pytest.approx(total_s, abs=0.01 * len(whole))
    after = [rows[name][2:] for name in shown if rows[name][2] is not None]
    assert sum(pct for _, pct in after) == pytest.approx(100.0, abs=1.0)
    assert rows["total"][2] < total_s and rows[profile_run.SETUP][2] is None  # setup and prefill excluded
    p = profile_run
    for name in (p.WORLD_MODEL, p.IMAGINATION, p.ACTOR_CRITIC, p.ENV, p.EVALUATION, p.CHECKPOINT,
                 p.MD_GENERATOR, p.MD_RELAY):
        assert whole[name][0] > 0, name
    assert whole[profile_run.OTHER][0] >= -0.01
    assert rows["env steps/s"][0] == pytest.approx(200 / total_s, rel=0.01)


def test_profile_refuses_a_bad_override_in_one_line():
    cmd = [sys.executable, str(BENCHMARKS / "profile_run.py"), "default", "--set", "run.no_such_key=1"]
    out = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=120)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "no_such_key" in out.stderr.strip().splitlines()[-1]


def test_gpu_check_cpu_only_prints_its_table_and_what_it_skipped():
    cmd = [sys.executable, str(BENCHMARKS / "gpu_check.py"), "--cpu-only", "--updates", "1"]
    out = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=600)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    agree = [line for line in lines if line.startswith("agreement CPU vs CPU (harness)")]
    assert len(agree) == 1 and " pass " in agree[0]
    assert "world model 0.0e+00, actor-critic 0.0e+00" in agree[0]  # the same device: no difference at all
    assert "same initial weights: True" in agree[0]
    timed = [line for line in lines if line.startswith("s/update ")]
    assert [re.search(r"dreamerv3 tiny (fp32|bf16)", line).group(1) for line in timed] == ["fp32", "bf16"]
    assert all(re.search(r" \d+\.\d{3} s ", line) for line in timed)
    env_row = [line for line in lines if line.startswith("DMC pixels: env + render")]
    run_row = [line for line in lines if line.startswith("DMC pixels: whole run")]
    assert len(env_row) == len(run_row) == 1 and "200 env steps" in run_row[0]
    rate = {name: float(re.search(r"([\d.]+) steps/s", row[0]).group(1)) for name, row in
            (("env", env_row), ("run", run_row))}
    assert 0 < rate["run"] < rate["env"]  # the whole run includes the env's time
    skipped = [line for line in lines if line.startswith("skipped (need a GPU): ")]
    assert len(skipped) == 1 and "agreement CPU vs cuda:0" in skipped[0] and "EGL on the GPU" in skipped[0]
    assert "seed-batching ceiling on CUDA" in skipped[0]


def test_bench_seed_batching_prints_the_ceiling_and_refuses_bad_input():
    cmd = [sys.executable, str(BENCHMARKS / "bench_seed_batching.py"), "--settings", "three-ring-mech",
           "--algos", "dreamerv3", "--seeds", "2", "--warmup", "0", "--reps", "1"]
    out = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=600)
    assert out.returncode == 0, out.stderr
    rows = [line.split() for line in out.stdout.splitlines() if line.startswith("three-ring-mech")]
    assert [r[2] for r in rows] == ["1", "2"]  # N = 1 is always the reference
    one, two = rows
    assert one[4] == "1.00x" and one[5] == "1.00x"  # x one seed, ceiling
    ratio, ceiling = float(two[4].rstrip("x")), float(two[5].rstrip("x"))
    assert ratio > 0 and abs(ceiling - 2 / ratio) < 0.01  # the ceiling is N over the time ratio
    bad = subprocess.run(cmd[:2] + ["--settings", "mars"], capture_output=True, text=True, env=_env())
    assert bad.returncode == 2 and "unknown setting 'mars'" in bad.stderr


def test_bench_compile_eager_row_and_a_bad_part():
    cmd = [sys.executable, str(BENCHMARKS / "bench_compile.py"), "--parts", "eager", "--updates", "1",
           "--warmup", "1"]
    out = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=300)
    assert out.returncode == 0, out.stderr
    row = [line for line in out.stdout.splitlines() if line.startswith("eager ")]
    assert len(row) == 1 and " 16x32 " in row[0] and "1.00x" in row[0]
    assert re.search(r"world_model [\d.]+, actor -?[\d.e-]+, critic [\d.]+", row[0])
    bad = subprocess.run(cmd[:2] + ["--parts", "eager,jit"], capture_output=True, text=True, env=_env(),
                         timeout=120)
    assert bad.returncode == 2 and "--parts takes eager, rssm-steps, imagination, wm-loss" in bad.stderr
