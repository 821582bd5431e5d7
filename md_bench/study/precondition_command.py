"""``md-bench study precondition RUN_DIR ...``: parsing and output for md_bench.study.precondition."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

__all__ = ["register_precondition"]


def register_precondition(which: Any) -> None:
    """Add ``md-bench study precondition`` to the study's subcommands."""
    p = which.add_parser(
        "precondition",
        help="has the world model learned Three-Ring's structure? (reward/V ring means, open-loop pushes)",
        description="For each run directory (state observations, replay chunks on disk), evaluate one "
        "checkpoint: the reward head's and the critic's means per ring over replay posteriors and over "
        "scripted-expert episodes (95%% episode-cluster bootstrap), and open-loop world-model pushes at "
        "gateway 1->2 and at closed walls against the true physics. Exit 0 when every run passes, 1 when "
        "one fails (docs/study.md, 'The precondition').",
    )
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR")
    p.add_argument("--checkpoint", default="checkpoint", metavar="NAME",
                   help="checkpoint folder inside each run directory (default checkpoint; e.g. a copy "
                   "such as ckpt_15000)")
    p.add_argument("--boot", type=int, default=2000, metavar="N", help="bootstrap resamples (default 2000)")
    p.add_argument("--out", type=Path, metavar="FILE.md",
                   help="also write the tables to this markdown file and the figures to FILE.json")
    p.set_defaults(func=run_precondition)


def run_precondition(args: argparse.Namespace) -> int:
    """Check each run; print (and optionally write) the tables; 0 when all pass."""
    from md_bench.atomic import write_atomic
    from md_bench.errors import UserError
    from md_bench.study.precondition import as_dict, check_run, format_precondition

    if args.boot < 1:
        raise UserError(f"--boot must be >= 1, got {args.boot}")
    blocks, data, passed = [], [], True
    for run in args.runs:
        if not (run / "run.json").is_file():
            raise UserError(f"{run}: not a run directory (no run.json)")
        result = check_run(run, run / args.checkpoint, boot=args.boot)
        if result is None:
            raise UserError(f"{run / args.checkpoint}: no checkpoint there")
        block = format_precondition(result)
        print(block, flush=True)
        blocks.append(block)
        data.append(as_dict(result))
        passed = passed and result.passed
    if args.out is not None:
        write_atomic(args.out, "\n".join(blocks))
        write_atomic(args.out.with_suffix(".json"), json.dumps(data, indent=1) + "\n")
        print(f"wrote {args.out} and {args.out.with_suffix('.json')}")
    return 0 if passed else 1

