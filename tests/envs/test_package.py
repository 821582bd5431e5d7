"""md-envs as its own distribution: `pip install ./envs` into a fresh venv gives Three-Ring without torch.

One venv is built per module (about 10 s from a warm pip cache or local index, so it stays in the default
suite); a script then runs inside it with ``python -I``, so only what was installed there is importable.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest
from packaging.requirements import Requirement

import md_envs
from md_envs import dmc
from md_envs.three_ring import ThreeRingEnv
from md_envs.three_ring.env import RING_REWARDS

ROOT = Path(__file__).resolve().parents[2]
SEED = 3

# Runs in the fresh venv. gymnasium.make("md_envs:...") imports the package itself; register_envs is
# Gymnasium's documented idiom for the second id. Prints one JSON object.
SCRIPT = r"""
import importlib.metadata as metadata
import importlib.util
import json
import sys
import warnings

import gymnasium
from gymnasium.utils.env_checker import check_env

env = gymnasium.make("md_envs:md_envs/ThreeRing-v0", render_mode="rgb_array")
obs, info = env.reset(seed=int(sys.argv[1]))
rings, rewards, truncated, terminated = [], [], False, False
while not (truncated or terminated):
    obs, reward, terminated, truncated, info = env.step(env.unwrapped.expert_action())
    rings.append(info["ring"])
    rewards.append(reward)
frame = env.render()

import md_envs

gymnasium.register_envs(md_envs)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    for env_id in ("md_envs/ThreeRing-v0", "md_envs/ThreeRingState-v0"):
        check_env(gymnasium.make(env_id, render_mode="rgb_array").unwrapped, skip_render_check=False)

try:
    gymnasium.make("md_envs/dmc-walker_walk-v0")
    dmc_error = None
except Exception as exc:
    dmc_error = [type(exc).__name__, str(exc)]

print(json.dumps({
    "torch": importlib.util.find_spec("torch") is not None,
    "dists": sorted(d.metadata["Name"].lower().replace("_", "-") for d in metadata.distributions()),
    "requires": metadata.requires("md-envs"),
    "dist_version": metadata.version("md-envs"),
    "version": md_envs.__version__,
    "package_file": md_envs.__file__,
    "obs": [list(obs.shape), str(obs.dtype)],
    "frame": [list(frame.shape), str(frame.dtype)],
    "rings": rings,
    "rewards": rewards,
    "terminated": terminated,
    "truncated": truncated,
    "checker_warnings": [str(w.message) for w in caught],
    "dmc_error": dmc_error,
}))
"""


@pytest.fixture(scope="module")
def standalone(tmp_path_factory) -> dict:
    """What SCRIPT saw in a venv holding only ``pip install -c constraints.txt ./envs``."""
    where = tmp_path_factory.mktemp("md_envs_venv")
    venv.create(where / "venv", with_pip=True)
    python = str(where / "venv" / "bin" / "python")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["MUJOCO_GL"] = "egl"
    install = [python, "-m", "pip", "install", "--quiet", "--disable-pip-version-check"]
    done = subprocess.run(
        [*install, "-c", str(ROOT / "constraints.txt"), str(ROOT / "envs")],
        capture_output=True, text=True, env=env, timeout=600,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    (where / "script.py").write_text(SCRIPT)
    ran = subprocess.run(
        [python, "-I", str(where / "script.py"), str(SEED)],
        capture_output=True, text=True, env=env, cwd=where, timeout=300,
    )
    assert ran.returncode == 0, ran.stdout + ran.stderr
    return {**json.loads(ran.stdout), "venv": str(where / "venv")}


def test_installs_gymnasium_numpy_pymunk_and_no_torch(standalone):
    assert not standalone["torch"]
    assert "md-envs" in standalone["dists"]
    for heavy in ("torch", "md-bench", "shimmy", "dm-control", "mujoco"):
        assert heavy not in standalone["dists"]
    # The package imported there is the installed copy, not this checkout's envs/.
    assert standalone["package_file"].startswith(standalone["venv"])
    requires = [Requirement(r) for r in standalone["requires"]]
    assert sorted(r.name for r in requires if r.marker is None) == ["gymnasium", "numpy", "pymunk"]
    dmc_extra = [r for r in requires if r.marker is not None and r.marker.evaluate({"extra": "dmc"})]
    assert sorted(r.name for r in dmc_extra) == ["dm-control", "mujoco", "packaging", "shimmy"]
    assert [r.extras for r in dmc_extra if r.name == "shimmy"] == [{"dm-control"}]


def test_version_is_the_distributions_own(standalone):
    assert standalone["version"] == standalone["dist_version"] == md_envs.__version__


def test_expert_episode_there_equals_the_one_here(standalone):
    # The same seed and policy in this process give the reference rollout, step for step.
    env = ThreeRingEnv(render_mode="rgb_array")
    env.reset(seed=SEED)
    rings, rewards, truncated = [], [], False
    while not truncated:
        _, reward, terminated, truncated, info = env.step(env.expert_action())
        assert not terminated
        rings.append(info["ring"])
        rewards.append(reward)
    assert standalone["rings"] == rings
    assert standalone["rewards"] == rewards
    assert standalone["truncated"] and not standalone["terminated"]
    # Dense rewards are the ring's reward at every step, and the expert gets to ring 3.
    assert rewards == [RING_REWARDS[ring - 1] for ring in rings]
    assert max(rings) == 3
    assert standalone["obs"] == [[64, 64, 3], "uint8"]
    assert standalone["frame"] == [[256, 256, 3], "uint8"]


def test_check_env_passes_there_without_warnings(standalone):
    assert standalone["checker_warnings"] == []


def test_dmc_task_without_the_extra_names_the_extra_in_one_line(standalone):
    kind, message = standalone["dmc_error"]
    assert kind == "MissingExtraError"
    assert "\n" not in message
    assert "dm_control" in message and "'dmc' extra" in message and "pip install './envs[dmc]'" in message


def test_only_the_settotalmass_warning_is_dropped_and_only_while_a_model_loads(caplog):
    absl = logging.getLogger("absl")
    known = "compiler attribute 'settotalmass' is deprecated and will be removed in a future release"
    with caplog.at_level(logging.WARNING), dmc._without_settotalmass_warning():
        absl.warning(known)
        absl.warning("compiler attribute 'other' is deprecated")
    absl.warning(known)
    assert [r.getMessage() for r in caplog.records] == ["compiler attribute 'other' is deprecated", known]


def test_dmc_models_load_without_the_settotalmass_warning(tmp_path):
    # cheetah's model is the one that sets settotalmass; loading it printed an absl warning before.
    pytest.importorskip("dm_control")
    code = "import md_envs; md_envs.make('cheetah_run', obs_type='proprio').reset(seed=0)"
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=300,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout == "" and done.stderr == ""
