"""The local launcher: GPU slots and per-run environments, a small sweep end to end, skip and retry."""

import pytest

from md_bench.errors import UserError
from md_bench.launch import worker
from md_bench.launch.child import LAUNCH_LOG, job_env, thread_count
from md_bench.launch.local import Slot, child_env, make_slots, run_local, visible_gpus
from md_bench.launch.lock import RunLock
from md_bench.launch.plan import classify, expand
from tests.launch import sweep_main
from tests.launch.probe_sweep import (
    KEYS,
    SET,
    STEPS,
    assert_complete,
    run_dir,
    spawn_sweep,
    steps_in,
    sweep_argv,
)


def _gpus(slots):
    return [s.gpus for s in slots]


def test_half_a_gpu_per_run_packs_two_runs_on_each_gpu():
    slots = make_slots(["0", "1"], 0.5, None, cores=8)
    assert _gpus(slots) == [("0",), ("1",), ("0",), ("1",)]
    assert {s.threads for s in slots} == {2}  # 8 cores shared by 4 runs
    assert _gpus(make_slots(["0", "1"], 0.5, 3, cores=8)) == [("0",), ("1",), ("0",)]
    assert _gpus(make_slots(["0", "1", "2", "3"], 2, None, cores=8)) == [("0", "1"), ("2", "3")]


def test_jobs_are_capped_by_gpu_slots_and_cores():
    notes = []
    assert _gpus(make_slots(["3", "5"], 1, 4, cores=8, note=notes.append)) == [("3",), ("5",)]
    assert "more than the 2 GPU slots" in notes[-1]
    slots = make_slots(["0"], 0.25, None, cores=2, note=notes.append)
    assert len(slots) == 2 and "do not fit the 2 usable cores" in notes[-1]
    cpu = make_slots([], 0, None, cores=6, cpus_per_run=2)
    assert _gpus(cpu) == [(), (), ()] and {s.threads for s in cpu} == {2}


@pytest.mark.parametrize("gpus, per_run, message", [
    ([], 1, "no GPU is visible"), (["0"], 0.3, "does not divide a GPU"), (["0"], 2, "at most the 1 visible"),
    (["0"], 1.5, "whole number of GPUs"),
])
def test_impossible_gpu_requests_are_user_errors(gpus, per_run, message):
    with pytest.raises(UserError, match=message):
        make_slots(gpus, per_run, None, cores=4)


def test_each_run_sees_only_its_gpu_and_the_matching_egl_device():
    base = {"CUDA_VISIBLE_DEVICES": "0,1", "MUJOCO_EGL_DEVICE_ID": "0", "PATH": "/bin"}
    env = child_env(Slot(1, ("1",), 3), base)
    assert env["CUDA_VISIBLE_DEVICES"] == env["MUJOCO_EGL_DEVICE_ID"] == "1" and env["OMP_NUM_THREADS"] == "3"
    cpu = child_env(Slot(0, (), 2), base)
    assert cpu["CUDA_VISIBLE_DEVICES"] == "" and "MUJOCO_EGL_DEVICE_ID" not in cpu
    mine = child_env(Slot(0, (), 2), {"OMP_NUM_THREADS": "1"})
    assert mine["OMP_NUM_THREADS"] == "1", "the user's choice wins"


def test_d9_the_users_thread_count_wins_for_omp_and_mkl_alike():
    mine = child_env(Slot(0, (), 2), {"OMP_NUM_THREADS": "1"})
    assert mine["MKL_NUM_THREADS"] == "1", "MKL follows the user's OMP_NUM_THREADS, not the slot's share"
    assert job_env(4, True, {"OMP_NUM_THREADS": "1"})["MKL_NUM_THREADS"] == "1"
    assert child_env(Slot(0, (), 3), {})["MKL_NUM_THREADS"] == "3" == job_env(3, True, {})["OMP_NUM_THREADS"]
    assert thread_count(4, {"MKL_NUM_THREADS": "2"}) == 2 and thread_count(4, {"OMP_NUM_THREADS": "x"}) == 4


@pytest.mark.parametrize("text, ids", [("2,3", ["2", "3"]), ("", []), ("-1", []), ("0,-1,2", ["0"]),
                                       ("GPU-ab12,GPU-cd34", ["GPU-ab12", "GPU-cd34"])])
def test_visible_gpus_follow_cuda_visible_devices(text, ids):
    assert visible_gpus({"CUDA_VISIBLE_DEVICES": text}) == ids


def test_small_sweep_end_to_end_then_nothing_to_do(tmp_path, monkeypatch, capsys):
    """2 algos x 2 seeds, two GPUs shared by 4 slots (fake ids: this torch sees no CUDA, the runs use CPU)."""
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "5,7")
    results = tmp_path / "res"
    assert sweep_main.main(sweep_argv(results, "--gpus-per-run", "0.5", "--jobs", "2")) == 0
    out = capsys.readouterr().out
    assert "4 runs: 4 to start" in out and "local: 2 runs at a time on GPUs 5,7 (0.5 per run)" in out
    assert "sweep: 4/4 done" in out
    assert_complete(results)
    devices = set()
    for key in KEYS:
        log = (run_dir(results, key) / LAUNCH_LOG).read_text()
        line = next(ln for ln in log.splitlines() if ln.startswith("md-bench worker pid"))
        gpu = line.split("CUDA_VISIBLE_DEVICES=")[1].split()[0]
        assert f"MUJOCO_EGL_DEVICE_ID={gpu}" in line
        devices.add(gpu)
    assert devices == {"5", "7"}, "two runs at a time go to different GPUs"

    assert sweep_main.main(sweep_argv(results)) == 0
    out = capsys.readouterr().out
    assert "4 runs: 4 done (skipped)" in out and "started" not in out
    assert all((run_dir(results, key) / LAUNCH_LOG).read_text().count("=== ") == 1 for key in KEYS)
    assert sweep_main.main(["status", str(results)]) == 0
    assert f"totals: 4 runs: 4 done; env steps {4 * STEPS:,}/{4 * STEPS:,} (100%)" in capsys.readouterr().out


def test_failed_runs_are_reported_and_retried_only_when_asked(tmp_path, monkeypatch, capsys):
    results = tmp_path / "res"

    def argv(*extra):  # the loss turns NaN at update 700 (env step 450, past the checkpoint at 300)
        base = sweep_argv(results, "--gpus-per-run", "0", "--jobs", "1", *extra, algos="probe", seeds="1")
        return [*base, "agent.nan_at_update=700"]

    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # D9: one slot would get every core; the user said 1
    assert sweep_main.main(argv()) == 1
    out = capsys.readouterr().out
    assert "local: 1 runs at a time on CPU, 1 thread each" in out
    assert "OMP_NUM_THREADS=1 MKL_NUM_THREADS=1" in (run_dir(results, KEYS[0]) / LAUNCH_LOG).read_text()
    assert "failed probe/three_ring/seed_0" in out and "non-finite loss (loss/probe) at update 700" in out
    assert "sweep: 0/1 done, 1 failed" in out
    log = run_dir(results, KEYS[0]) / LAUNCH_LOG
    assert log.read_text().count("=== ") == 1

    assert sweep_main.main(argv()) == 1
    out = capsys.readouterr().out
    assert "1 failed (skipped; --retry-failed reruns them)" in out
    assert "failed earlier (not rerun; --retry-failed reruns it): probe/three_ring/seed_0: non-finite" in out
    assert log.read_text().count("=== ") == 1, "a failed run is not started again"

    assert sweep_main.main(argv("--retry-failed")) == 1
    assert "1 to retry" in capsys.readouterr().out
    assert log.read_text().count("=== ") == 2, "--retry-failed starts it again (from its last checkpoint)"


def test_worker_exit_codes(tmp_path, monkeypatch):
    out = tmp_path / "run"
    args = ["--algo", "probe", "--env", "three_ring", "--preset", "tiny", "--seed", "0", "--out", str(out),
            "--set", f"run.steps={STEPS}", "env.obs=state", *SET]
    with RunLock(out):
        assert worker.run(args) == worker.EXIT_BUSY
    assert not (out / "run.json").exists(), "a busy run is not touched"
    assert worker.run([*args[:1], "nope", *args[2:]]) == worker.EXIT_USER_ERROR
    monkeypatch.setenv("PROBE_RAISE_AT_UPDATE", "50")
    assert worker.run(args) == worker.EXIT_FAILED
    saved = (out / "run.json").read_text()
    assert '"status": "failed"' in saved and "crashed: RuntimeError: probe exploded" in saved


@pytest.mark.slow
def test_sweep_with_the_real_dreamerv3_agent(tmp_path, capsys):
    """The issue's sweep with a real learner: dreamerv3 and the probe, 2 seeds each, 300 env steps, on CPU."""
    from md_bench import agents

    try:
        agents.get("dreamerv3")
    except UserError:
        pytest.skip("md_bench.agents has no dreamerv3 yet")
    results = tmp_path / "res"
    argv = ["run", "--algo", "dreamerv3,probe", "--env", "three_ring", "--seeds", "2", "--obs", "state",
            "--steps", "300", "--device", "cpu", "--results", str(results), "--gpus-per-run", "0",
            "--set", *SET]
    assert sweep_main.main(argv) == 0
    assert "sweep: 4/4 done" in capsys.readouterr().out
    for algo in ("dreamerv3", "probe"):
        for seed in (0, 1):
            folder = results / "three-ring" / algo / "three_ring" / f"seed_{seed}"
            assert steps_in(folder / "eval.csv") == [200, 300]


def test_a_run_taken_by_another_sweep_after_planning_waits_while_the_others_go_first(tmp_path):
    """Two sweeps on one results directory: the one that finds a run held runs its other runs first."""
    overrides = ["run.steps=300", "env.obs=state", *SET]
    specs = expand(["probe"], ["three_ring"], [0, 1], "tiny", overrides, tmp_path)
    planned = [classify(spec) for spec in specs]  # both new: the other sweep takes seed_0 only now
    other = RunLock(specs[0].out)
    assert other.acquire()
    lines = []

    def say(line):
        lines.append(line)
        if "] done probe/three_ring/seed_1" in line:
            other.release()  # the other sweep lets seed_0 go unfinished: this one must run it now

    final, interrupted = run_local(planned, make_slots([], 0, 1, cores=1, note=say), say=say, poll_s=0.05,
                                   recheck_s=0.1)
    started = [line.split(" started ")[1].split()[0] for line in lines if " started " in line]
    assert started == ["probe/three_ring/seed_1", "probe/three_ring/seed_0"], lines
    assert "probe/three_ring/seed_0 is held by" in lines[0] and "running others first" in lines[0]
    assert not interrupted and {o.state for o in final.values()} == {"done"}
    assert (specs[0].out / LAUNCH_LOG).read_text().count("=== ") == 1, "never started while held"


@pytest.mark.slow
def test_two_sweeps_on_one_results_directory_share_out_the_runs(tmp_path):
    """Two sweep processes, one run at a time each: every run is trained exactly once, by one of them."""
    results = tmp_path / "res"
    argv = sweep_argv(results, "--gpus-per-run", "0", "--jobs", "1")
    sweeps = [spawn_sweep(argv, tmp_path / f"sweep{i}.log", PROBE_UPDATE_SLEEP="0.002") for i in (0, 1)]
    assert [s.wait(300) for s in sweeps] == [0, 0], [(tmp_path / f"sweep{i}.log").read_text() for i in (0, 1)]
    assert_complete(results)
    for key in KEYS:
        assert (run_dir(results, key) / LAUNCH_LOG).read_text().count("md-bench worker pid") == 1, key
    trained = [sum(" done " in line and "finished by another process" not in line
                   for line in (tmp_path / f"sweep{i}.log").read_text().splitlines()) for i in (0, 1)]
    assert sum(trained) == len(KEYS) and min(trained) >= 1, trained
