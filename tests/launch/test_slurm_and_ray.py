"""The small sweep through submitit's local executor (with a preemption) and through a local Ray instance."""

import json
import os
import pickle
import signal
import sys
import time

import pytest

from md_bench.errors import EXIT_STOPPED, UserError
from md_bench.launch.child import LAUNCH_LOG
from md_bench.launch.lock import holder
from md_bench.launch.optional import require
from md_bench.launch.slurm import SlurmOptions, SlurmRun, submit
from tests.launch.probe_sweep import KEYS, assert_complete, run_dir, spawn_sweep, steps_in, sweep_argv


def _parent(pid):
    with open(f"/proc/{pid}/stat") as handle:
        return int(handle.read().rsplit(")", 1)[1].split()[1])


def _wait_until(condition, sweep, log, timeout=120.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline and sweep.poll() is None, log.read_text()
        time.sleep(0.02)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc to find the job process")
def test_submitit_local_sweep_requeues_timed_out_and_preempted_runs_and_resumes_them(tmp_path):
    """What Slurm sends, as submitit expects it: SIGUSR2 to the job before its time limit; on preemption
    SIGTERM to every process of the job, then SIGUSR2. Both runs are requeued and resume."""
    pytest.importorskip("submitit")
    results, log = tmp_path / "res", tmp_path / "sweep.log"
    argv = sweep_argv(results, "--launcher", "slurm", "--submitit-cluster", "local", "--gpus-per-run", "0",
                      "--cpus-per-run", "1", "--time", "30")
    sweep = spawn_sweep(argv, log, PROBE_UPDATE_SLEEP="0.002")
    timed_out, preempted = run_dir(results, KEYS[0]), run_dir(results, KEYS[1])

    def part_way(folder):
        return (folder / "eval.csv").exists() and bool(steps_in(folder / "eval.csv")) and holder(folder)

    _wait_until(lambda: part_way(timed_out) and part_way(preempted), sweep, log)
    worker = holder(preempted).pid
    job = _parent(worker)
    os.kill(_parent(holder(timed_out).pid), signal.SIGUSR2)
    os.kill(worker, signal.SIGTERM)
    os.kill(job, signal.SIGTERM)
    _wait_until(lambda: holder(preempted) is None or holder(preempted).pid != worker, sweep, log)
    os.kill(job, signal.SIGUSR2)
    assert sweep.wait(240) == 0, log.read_text()
    text = log.read_text()
    assert "submitit (local): 4 array tasks" in text and "sweep: 4/4 done" in text
    assert_complete(results)
    for folder in (timed_out, preempted):
        counters = json.loads((folder / "checkpoint" / "state.json").read_text())["counters"]
        assert counters["resumes"] == 1, "the requeued task resumed the run from the checkpoint it wrote"
        assert (folder / LAUNCH_LOG).read_text().count("=== ") == 2
        assert "stopped by SIGTERM" in (folder / LAUNCH_LOG).read_text()


def test_slurm_run_pickles_without_its_process():
    run = SlurmRun(grace_s=5, cpus=2)
    run._child = object()
    clone = pickle.loads(pickle.dumps(run))
    assert clone._child is None and (clone.grace_s, clone.cpus) == (5, 2)


def test_ray_sweep_on_a_local_instance_stopped_by_ctrl_c_and_resumed(tmp_path):
    pytest.importorskip("ray")
    results, log = tmp_path / "res", tmp_path / "sweep1.log"
    argv = sweep_argv(results, "--launcher", "ray", "--gpus-per-run", "0", "--cpus-per-run", "1")
    sweep = spawn_sweep(argv, log, PROBE_UPDATE_SLEEP="0.002")
    first = run_dir(results, KEYS[0])
    _wait_until(lambda: (first / "eval.csv").exists() and bool(steps_in(first / "eval.csv")), sweep, log)
    sweep.send_signal(signal.SIGINT)  # ray.cancel: each running task's run writes a checkpoint
    assert sweep.wait(120) == EXIT_STOPPED, log.read_text()
    assert "stopping: cancelling" in log.read_text()
    assert "stopped by SIGTERM" in (first / LAUNCH_LOG).read_text()

    again = spawn_sweep(argv, tmp_path / "sweep2.log")
    assert again.wait(240) == 0, (tmp_path / "sweep2.log").read_text()
    text = (tmp_path / "sweep2.log").read_text()
    assert "ray: " in text and "tasks, 1 CPUs and 0 GPUs each" in text and "sweep: 4/4 done" in text
    assert_complete(results)
    assert json.loads((first / "checkpoint" / "state.json").read_text())["counters"]["resumes"] == 1


@pytest.mark.parametrize("module, extra", [("submitit", "slurm"), ("ray", "ray")])
def test_a_missing_extra_says_how_to_install_it(module, extra, monkeypatch):
    monkeypatch.setitem(sys.modules, module, None)  # import now raises ImportError
    with pytest.raises(UserError, match=rf"needs {module}, which is not installed; install it with "
                                        rf"pip install 'md-bench\[{extra}\]'"):
        require(module)


def test_slurm_options_reach_the_executor(tmp_path, monkeypatch):
    submitit = pytest.importorskip("submitit")
    seen = {}

    class Recorder:
        def __init__(self, folder, cluster, **kwargs):
            seen.update(folder=folder, cluster=cluster, **kwargs)

        def update_parameters(self, **kwargs):
            seen.update(kwargs)

        def map_array(self, fn, items):
            seen["fn"], seen["items"] = fn, list(items)
            return []

    monkeypatch.setattr(submitit, "AutoExecutor", Recorder)
    options = SlurmOptions(folder=tmp_path, partition="gpu", time_min=240, gpus=1, cpus=8,
                           array_parallelism=16, extra={"account": "rl"}, setup=("module load cuda",))
    assert submit(["spec-a", "spec-b"], options) == []
    assert (seen["slurm_partition"], seen["timeout_min"], seen["gpus_per_node"], seen["cpus_per_task"]) == (
        "gpu", 240, 1, 8)
    assert seen["slurm_array_parallelism"] == 16 and seen["slurm_signal_delay_s"] == 120
    assert seen["slurm_additional_parameters"] == {"account": "rl"}
    assert seen["slurm_setup"] == ["module load cuda"]
    assert isinstance(seen["fn"], SlurmRun) and seen["items"] == ["spec-a", "spec-b"]
    assert (seen["cluster"], seen["slurm_max_num_timeout"]) == ("slurm", 30)
