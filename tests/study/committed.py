"""What git keeps of a study's run directories (the names .gitignore leaves out), for the tests."""

import shutil

#: Names .gitignore keeps out of results/three_ring/<budget>/runs/ (checkpoints, replay, locks, logs).
NOT_COMMITTED = ("checkpoint", "checkpoint.old", "checkpoint.tmp", "replay", "tb", "videos", "lock",
                 "lock.json", "launch.log", ".sweeps")


def copy_committed(runs, to):
    """The run directories as a fresh clone has them: only the small files."""
    shutil.copytree(runs, to, ignore=lambda _, names: [n for n in names if n in NOT_COMMITTED])
