import os

import pytest

from md_bench.launch.plugins import PLUGINS_ENV, load_plugins
from tests.launch.probe_sweep import PLUGIN, REPO


@pytest.fixture(autouse=True)
def probe_plugin(monkeypatch):
    """Probe algorithms here and in every worker process (through MD_BENCH_PLUGINS and PYTHONPATH)."""
    path = os.environ.get("PYTHONPATH")
    monkeypatch.setenv("PYTHONPATH", str(REPO) + (os.pathsep + path if path else ""))
    monkeypatch.setenv(PLUGINS_ENV, PLUGIN)
    for name in ("PROBE_UPDATE_SLEEP", "PROBE_RAISE_AT_UPDATE", "CUDA_VISIBLE_DEVICES",
                 "MUJOCO_EGL_DEVICE_ID", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.delenv(name, raising=False)
    load_plugins()
