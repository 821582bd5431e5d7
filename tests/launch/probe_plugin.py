"""Registers the training tests' probe agent as ``probe`` and ``probe_b`` in any process that imports it.

Sweeps run each run in a fresh process; naming this module in ``MD_BENCH_PLUGINS`` makes the probe
algorithms known there. ``PROBE_UPDATE_SLEEP`` (seconds) slows every update, so a test can interrupt a
run part-way through at a predictable point; ``PROBE_RAISE_AT_UPDATE`` makes that update raise an
ordinary exception (a crash that is not a non-finite loss).
"""

import os
import time

from md_bench import agents
from md_bench.errors import UserError
from tests.training.probe_agent import ProbeAgent, ProbeConfig

ALGOS = ("probe", "probe_b")


class SlowProbeAgent(ProbeAgent):
    def update(self, batch):
        delay = float(os.environ.get("PROBE_UPDATE_SLEEP", "0"))
        if delay:
            time.sleep(delay)
        if int(self.updates) + 1 == int(os.environ.get("PROBE_RAISE_AT_UPDATE", "-1")):
            raise RuntimeError("probe exploded")
        return super().update(batch)


def _install():
    previous = getattr(agents, "get", None)
    if getattr(previous, "probe_plugin", False):
        return

    def get(algo):
        if algo in ALGOS:
            return SlowProbeAgent, ProbeConfig
        if previous is None:
            raise UserError(f"unknown algo {algo!r}; allowed: {', '.join(ALGOS)}")
        return previous(algo)

    get.probe_plugin = True
    agents.get = get


_install()
