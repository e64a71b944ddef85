"""The simulation's process pools: the initializer runs before the jobs, a worker ends with a killed parent."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from selgrasp.sim.pool import PARENT_POLL_S, process_pool

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads process states from Linux's /proc")

# A parent that starts a worker, prints its process id, and waits to be killed.
PARENT = """
import os, time
from selgrasp.sim.pool import process_pool
pool = process_pool(1)
print(pool.submit(os.getpid).result(), flush=True)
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


def test_a_worker_ends_when_its_parent_is_killed():
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True)
    try:
        worker = int(parent.stdout.readline())
    finally:
        parent.send_signal(signal.SIGKILL)
        parent.wait()
    assert _running(worker)
    deadline = time.monotonic() + 10 * PARENT_POLL_S + 5
    while _running(worker) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _running(worker), f"worker {worker} outlived its parent"
