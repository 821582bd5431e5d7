"""The small sweep through submitit's local executor (with a preemption) and through a local Ray instance."""

import json
import os
import pickle
import signal
import sys
import time

import pytest

from md_bench.errors import UserError
from md_bench.launch.child import LAUNCH_LOG
from md_bench.launch.lock import holder
from md_bench.launch.optional import require
from md_bench.launch.slurm import SlurmOptions, SlurmRun, submit
from tests.launch.probe_sweep import KEYS, assert_complete, run_dir, spawn_sweep, steps_in, sweep_argv


def _parent(pid):
    with open(f"/proc/{pid}/stat") as handle:
        return int(handle.read().rsplit(")", 1)[1].split()[1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc to find the job process")
def test_submitit_local_sweep_requeues_a_preempted_run_and_resumes_it(tmp_path):
    pytest.importorskip("submitit")
    results = tmp_path / "res"
    argv = sweep_argv(results, "--launcher", "slurm", "--submitit-cluster", "local", "--gpus-per-run", "0",
                      "--cpus-per-run", "1", "--time", "30")
    sweep = spawn_sweep(argv, tmp_path / "sweep.log", PROBE_UPDATE_SLEEP="0.002")
    victim = run_dir(results, KEYS[0])
    deadline = time.monotonic() + 120
    while not ((victim / "eval.csv").exists() and steps_in(victim / "eval.csv") and holder(victim)):
        assert time.monotonic() < deadline and sweep.poll() is None, (tmp_path / "sweep.log").read_text()
        time.sleep(0.02)
    # What Slurm does before a time limit or a preemption: SIGUSR2 to the job's process (submitit's).
    os.kill(_parent(holder(victim).pid), signal.SIGUSR2)
    assert sweep.wait(240) == 0, (tmp_path / "sweep.log").read_text()
    log = (tmp_path / "sweep.log").read_text()
    assert "submitit (local): 4 array tasks" in log and "sweep: 4/4 done" in log
    assert_complete(results)
    counters = json.loads((victim / "checkpoint" / "state.json").read_text())["counters"]
    assert counters["resumes"] == 1, "the requeued task resumed the run from the checkpoint it wrote"
    assert (victim / LAUNCH_LOG).read_text().count("=== ") == 2
    assert "stopped by SIGTERM" in (victim / LAUNCH_LOG).read_text()


def test_slurm_run_pickles_without_its_process():
    run = SlurmRun(grace_s=5, cpus=2)
    run._child = object()
    clone = pickle.loads(pickle.dumps(run))
    assert clone._child is None and (clone.grace_s, clone.cpus) == (5, 2)


def test_ray_sweep_on_a_local_instance(tmp_path):
    pytest.importorskip("ray")
    results = tmp_path / "res"
    argv = sweep_argv(results, "--launcher", "ray", "--gpus-per-run", "0", "--cpus-per-run", "1")
    sweep = spawn_sweep(argv, tmp_path / "sweep.log")
    assert sweep.wait(240) == 0, (tmp_path / "sweep.log").read_text()
    log = (tmp_path / "sweep.log").read_text()
    assert "ray: 4 tasks, 1 CPUs and 0 GPUs each" in log and "sweep: 4/4 done" in log
    assert_complete(results)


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
