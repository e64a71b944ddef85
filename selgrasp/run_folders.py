"""Resumable run folders (``ablation``, ``make-dataset``, ``make-grasp-data``, ``train-*``): one run at a time,
records that survive a kill.

``locked(folder, command)`` (or the ``locking`` decorator) holds an exclusive ``flock`` on
``folder/.selgrasp.lock`` for the run (the kernel drops it when the process dies, even by ``kill -9``); a
second run is refused with the holder's command, pid, host and start time. ``read_records`` reads a
JSON-lines file, setting aside (with a warning naming file and line) any line that is not a whole record, so
those trials are simply run again; ``RecordWriter`` appends one record per line, flushed and ``fsync``-ed
before the next.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import inspect
import json
import logging
import os
import socket
import time
from pathlib import Path

from .errors import UsageError

log = logging.getLogger("selgrasp")
LOCK_NAME = ".selgrasp.lock"


@contextlib.contextmanager
def locked(folder, command: str):
    """Hold ``folder``'s run lock (made, with the folder, if missing) for the block; ``UsageError`` (a
    ``ValueError``) naming the holder if another process has it."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        file = open(folder / LOCK_NAME, "a+")  # noqa: SIM115 (closed by the with block below)
    except OSError as err:  # an existing file, a folder that cannot be made or written
        raise UsageError(f"{folder}: expected a folder this run can write, got {err.strerror or err}") from None
    with file:
        try:
            fcntl.flock(file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            file.seek(0)
            holder = file.read().strip() or "another process"
            raise UsageError(f"{folder} is in use by {holder}; wait for it to finish or write to another folder") \
                from None
        file.seek(0)
        file.truncate()
        file.write(f"selgrasp {command} (pid {os.getpid()} on {socket.gethostname()}, since "
                   f"{time.strftime('%Y-%m-%d %H:%M:%S')})\n")
        file.flush()
        try:
            yield folder
        finally:
            file.truncate(0)
            fcntl.flock(file, fcntl.LOCK_UN)


def check_free(folder, command: str) -> None:
    """Refuse now what ``locked`` would refuse once the command has loaded its modules (seconds later)."""
    with locked(folder, command):
        pass


def locking(argument: str, command: str):
    """Decorator: the function runs holding the lock of the folder its ``argument`` names (when not None)."""
    def wrap(fn):
        signature = inspect.signature(fn)

        @functools.wraps(fn)
        def run(*args, **kwargs):
            folder = signature.bind(*args, **kwargs).arguments.get(argument)
            if folder is None:
                return fn(*args, **kwargs)
            with locked(folder, command):
                return fn(*args, **kwargs)

        return run

    return wrap


def read_records(path, check=None) -> list[dict]:
    """The records of the JSON-lines file ``path`` (none if it is missing). A line that is not a JSON object,
    or for which ``check(record)`` raises ``KeyError``/``ValueError`` (a record without the expected keys), is
    moved to ``<path>.damaged`` and the file rewritten without it (each with a warning naming file and line):
    its trial is run again, and a later append never lands on a cut line."""
    path = Path(path)
    if not path.is_file():
        return []
    records, damaged = [], []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            if not isinstance(record, dict):
                raise ValueError(f"expected a JSON object, got {type(record).__name__}")
            if check:
                check(record)
        except (ValueError, KeyError) as err:
            log.warning("%s:%d: not a whole record (%s); set aside in %s.damaged, its trial runs again",
                        path, number, f"{type(err).__name__}: {err}", path.name)
            damaged.append(line)
            continue
        records.append(record)
    if damaged:
        with open(path.with_name(path.name + ".damaged"), "a") as file:
            file.write("".join(line + "\n" for line in damaged))
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text("".join(json.dumps(r) + "\n" for r in records))
        os.replace(tmp, path)
    return records


class RecordWriter:
    """Appends records to a JSON-lines file, each on disk (flushed and ``fsync``-ed) before the next."""

    def __init__(self, path):
        self.file = open(path, "a")  # noqa: SIM115 (closed by close / the with block)

    def write(self, record: dict) -> None:
        self.file.write(json.dumps(record) + "\n")
        self.file.flush()
        os.fsync(self.file.fileno())

    def close(self) -> None:
        self.file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
