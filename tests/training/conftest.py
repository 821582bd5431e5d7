import pytest

from md_bench import agents
from tests.training.probe_agent import ProbeAgent, ProbeConfig


@pytest.fixture
def probe_algo(monkeypatch):
    """``--algo probe`` is the probe agent (tests/training/probe_agent.py) in this process."""
    real_get = agents.get

    def get(algo):
        return (ProbeAgent, ProbeConfig) if algo == "probe" else real_get(algo)

    monkeypatch.setattr(agents, "get", get)
