"""Synthetic learning curves with a known shape, to try the commands and to draw the figures in the docs.

Return of method m on task k at env step t: A_mk * (1 - exp(-t / tau_m)), with A_mk jittered per seed
(relative std `spread`) and Gaussian noise per point (relative std `noise`). Every seed logs on its own
slightly shifted steps, so the curves exercise the alignment onto a common grid.
`python -m md_bench.analysis.synthetic OUT.csv` writes them as a tidy CSV.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from md_bench.analysis.outputs import write_atomic

__all__ = ["synthetic_curves"]

# (asymptote as a fraction of the task's scale, time constant in env steps) per method.
_METHODS: dict[str, tuple[float, float]] = {
    "dreamerv2": (0.80, 3.5e5),
    "dreamerv3": (0.90, 2.5e5),
    "md_h15": (0.95, 1.5e5),
}
_TASKS: dict[str, float] = {
    "cartpole_swingup": 870.0,
    "cheetah_run": 900.0,
    "hopper_hop": 450.0,
    "walker_walk": 970.0,
}


def synthetic_curves(
    seeds: int = 5,
    budget: float = 1e6,
    every: float = 2e4,
    noise: float = 0.04,
    spread: float = 0.04,
    seed: int = 0,
) -> pd.DataFrame:
    """Tidy `algo, task, seed, step, return`; md_h15 has two seeds fewer on hopper_hop (uneven counts)."""
    rng = np.random.default_rng(seed)
    rows = []
    for algo, (asymptote, tau) in _METHODS.items():
        for task, scale in _TASKS.items():
            n = seeds - 2 if (algo, task) == ("md_h15", "hopper_hop") else seeds
            for s in range(n):
                shift = rng.uniform(0.0, every)
                steps = np.arange(shift, budget + 1e-9, every)
                top = scale * asymptote * (1.0 + rng.normal(0.0, spread))
                clean = top * (1.0 - np.exp(-steps / tau))
                ys = clean + rng.normal(0.0, noise * scale, size=steps.shape)
                rows.append(
                    pd.DataFrame(
                        {"algo": algo, "task": task, "seed": s, "step": np.round(steps), "return": ys}
                    )
                )
    return pd.concat(rows, ignore_index=True)


def main(argv: list[str] | None = None) -> int:
    """Write the synthetic curves to the CSV path given on the command line."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m md_bench.analysis.synthetic OUT.csv", file=sys.stderr)
        return 2
    write_atomic(Path(args[0]), synthetic_curves().to_csv(index=False, float_format="%.3f"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
