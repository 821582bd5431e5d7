import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest


def write_run(
    root: Path,
    algo: str,
    task: str,
    seed: int,
    steps,
    returns,
    status: str = "done",
    budget: float | None = None,
    layout: str | None = None,
) -> Path:
    """A run directory as the training loop writes it (run.json, eval.csv, scores.csv)."""
    run = root / (layout or f"dmc/{algo}/{task}/seed_{seed}")
    run.mkdir(parents=True)
    steps = list(steps)
    meta = {
        "algo": algo,
        "task": task,
        "suite": "dmc",
        "seed": seed,
        "preset": "tiny",
        "status": status,
        "env_steps": steps[-1] if steps else 0,
        "budget": budget or (steps[-1] if steps else 1000),
        "config": {},
        "versions": {},
    }
    (run / "run.json").write_text(json.dumps(meta))
    pd.DataFrame({"step": steps, "return": list(returns), "episodes": 10}).to_csv(
        run / "eval.csv", index=False
    )
    pd.DataFrame({"step": steps, "return": list(returns), "length": 500}).to_csv(
        run / "scores.csv", index=False
    )
    return run


def tidy(rows: dict[tuple[str, str, int], tuple[list[float], list[float]]]) -> pd.DataFrame:
    """{(algo, task, seed): (steps, returns)} -> the tidy long frame the loaders return."""
    frames = [
        pd.DataFrame(
            {
                "algo": a,
                "task": t,
                "seed": str(s),
                "step": np.asarray(x, float),
                "return": np.asarray(y, float),
            }
        )
        for (a, t, s), (x, y) in rows.items()
    ]
    return pd.concat(frames, ignore_index=True)


@pytest.fixture
def repo_root() -> Path:
    return Path(__file__).resolve().parents[2]


@pytest.fixture
def paper_tex(repo_root: Path) -> str:
    """The paper's LaTeX source, shipped beside the checkout (skips where it is not)."""
    path = repo_root.parent / "shared" / "paper" / "mind_dreamer.tex"
    if not path.is_file():
        pytest.skip(f"{path} is not here")
    return path.read_text(encoding="utf-8")


def write_scores(path: Path, records: list[dict]) -> Path:
    """A DreamerV3 scores file (gzipped when the name ends in .gz)."""
    import gzip

    text = json.dumps(records)
    if str(path).endswith(".gz"):
        with gzip.open(path, "wt") as f:
            f.write(text)
    else:
        path.write_text(text)
    return path


@pytest.fixture
def make_scores():
    return write_scores


@pytest.fixture
def make_run():
    return write_run


@pytest.fixture
def make_tidy():
    return tidy
