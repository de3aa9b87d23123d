"""Process helpers the crash and signal tests share: a process's children, whether its group lives,
and a run-grid launcher that SIGKILLs itself at its Nth trials-index write."""

from __future__ import annotations

import os
from pathlib import Path

# run-grid with the index write replaced by a SIGKILL of the process at its Nth call: that batch's
# samples files are on disk, their rows never reach the index
KILL_AT_INDEX = """
import os, signal, sys
from pathlib import Path
from longreach.experiments import trials
real, calls, kill_at = trials.write_parquet, [0], int(os.environ["KILL_AT_INDEX"])
def write_parquet(df, path, *args, **kwargs):
    if Path(path).name == trials.TRIALS_FILE:
        calls[0] += 1
        if calls[0] == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
    return real(df, path, *args, **kwargs)
trials.write_parquet = write_parquet
sys.argv = ["longreach", *sys.argv[1:]]
from longreach.cli import main
main()
"""


def children(pid: int) -> list[int]:
    """The ids of the processes whose parent is ``pid`` (from /proc)."""
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                status = (entry / "status").read_text()
            except OSError:
                continue
            if f"\nPPid:\t{pid}\n" in status:
                kids.append(int(entry.name))
    return kids


def group_alive(pgid: int) -> bool:
    """Whether any process of the group ``pgid`` is still there."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True
