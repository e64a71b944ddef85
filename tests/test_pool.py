"""The simulation's process pools: initializers run in each worker, and workers end with a killed parent."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from selgrasp.sim.pool import PARENT_POLL_S, process_pool

# A parent that starts two workers, prints their process ids, and waits to be killed.
PARENT = """
import os, sys, time
from selgrasp.sim.pool import process_pool
pool = process_pool(2)
pids = set()
for _ in range(100):  # until both workers have answered
    pids |= {f.result() for f in [pool.submit(os.getpid) for _ in range(8)]}
    if len(pids) == 2:
        break
print(*sorted(pids), flush=True)
time.sleep(600)
"""


def _running(pid: int) -> bool:
    """Whether ``pid`` is a live process (an exited one left unreaped by its new parent does not count)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


def test_the_initializer_runs_before_the_jobs(tmp_path):
    with process_pool(2, os.chdir, (str(tmp_path),)) as pool:
        assert {f.result() for f in [pool.submit(os.getcwd) for _ in range(6)]} == {str(tmp_path)}


def test_workers_end_when_their_parent_is_killed():
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True)
    try:
        workers = [int(pid) for pid in parent.stdout.readline().split()]
    finally:
        parent.send_signal(signal.SIGKILL)
        parent.wait()
    assert len(workers) == 2 and all(_running(pid) for pid in workers)
    deadline = time.monotonic() + 10 * PARENT_POLL_S + 5
    while any(_running(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_running(pid) for pid in workers), f"workers {workers} outlived their parent"
