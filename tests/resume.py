"""Kill a training run after its checkpoint and resume it: the shared body of every agent's resume test."""

import json
from dataclasses import dataclass
from pathlib import Path

import pytest

from md_bench.training import resolve_config, train
from md_bench.training.run_dir import RunDir


@dataclass
class KillAndResume:
    """The uninterrupted reference run and the killed-then-resumed run of the same config."""

    reference: object  # RunResult of the reference
    resumed: object  # RunResult of the resumed run
    run: Path
    reference_dir: Path

    def rows(self, which: str = "run") -> list[dict]:
        """metrics.jsonl rows of the resumed run (or of the ``reference``)."""
        path = self.run if which == "run" else self.reference_dir
        return [json.loads(line) for line in (path / "metrics.jsonl").read_text().splitlines()]

    def meta(self, which: str = "run") -> dict:
        """run.json of the resumed run (or of the ``reference``)."""
        return RunDir(self.run if which == "run" else self.reference_dir).read_meta()


def kill_and_resume(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, algo: str, agent_cls: type,
                    overrides: list[str], kill_at_update: int, task: str = "sign_match") -> KillAndResume:
    """Train a reference; train again, raising SystemExit at ``kill_at_update``; rerun to resume."""
    cfg = resolve_config(algo, "tiny", task, overrides)
    reference = train(cfg, tmp_path / "reference")
    real_update = agent_cls.update

    def crashing_update(self, batch):
        if self.updates == kill_at_update:
            raise SystemExit("simulated kill")
        return real_update(self, batch)

    monkeypatch.setattr(agent_cls, "update", crashing_update)
    with pytest.raises(SystemExit):
        train(cfg, tmp_path / "run")
    monkeypatch.setattr(agent_cls, "update", real_update)
    resumed = train(cfg, tmp_path / "run")
    result = KillAndResume(reference, resumed, tmp_path / "run", tmp_path / "reference")
    assert [r["updates"] for r in result.rows()] == [r["updates"] for r in result.rows("reference")], (
        "a metric row missing or doubled")
    assert result.meta()["updates"] == result.meta("reference")["updates"]
    assert result.meta()["status"] == "done"
    return result
