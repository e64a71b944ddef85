"""Where a command's results go: checked before any work, written whole or not at all.

``OutputFolder`` (``plan``, ``demo``, ``example``, ``eval-*``): a run writes into a fresh folder beside
``--out`` and that folder replaces ``--out`` only once every file is written, so a folder never mixes two
runs (a run that finds no grasp leaves no earlier ``trajectory.csv`` behind) and a failed run leaves the
previous results untouched. Only a folder holding nothing but the command's own kind of files is replaced;
any other is refused, never deleted.
``OutputFile`` (``check``): the same for one file (written beside it, then renamed over it).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path


def _writable_parent(path: Path, what: str) -> Path:
    """``path``'s folder, made if missing; an error naming ``what`` if it cannot be, or is not writable."""
    parent = path.absolute().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=parent, prefix=f".{path.name}.probe-"):
            pass
    except OSError as err:
        raise ValueError(f"{what}: cannot write into {parent} ({err.strerror or err})") from None
    return parent


class OutputFolder:
    """``--out`` checked now (not a file, its folder writable, new, empty or an earlier run's: nothing in it
    but files named as ``outputs``, the command's name patterns); ``writing()`` later gives the folder to fill
    and puts it in place when the block ends without an error."""

    def __init__(self, path, outputs: tuple[str, ...], what: str = "--out"):
        self.path, self.what = Path(path), what
        if self.path.exists() and not self.path.is_dir():
            raise ValueError(f"{what}: expected a folder, got the existing file {self.path}")
        if self.path.is_dir():
            foreign = [p.name for p in self.path.iterdir() if p.is_dir() or not any(p.match(o) for o in outputs)]
            if foreign:
                raise ValueError(f"{what}: {self.path} holds files no selgrasp run wrote ({', '.join(foreign[:3])}"
                                 f"{', ...' if len(foreign) > 3 else ''}); give a new or empty folder")
        self.parent = _writable_parent(self.path, what)

    @contextlib.contextmanager
    def writing(self):
        staging = Path(tempfile.mkdtemp(dir=self.parent, prefix=f".{self.path.name}.partial-"))
        try:
            yield staging
            old = None
            if self.path.exists():
                old = Path(tempfile.mkdtemp(dir=self.parent, prefix=f".{self.path.name}.old-"))
                os.replace(self.path, old / "run")
            os.replace(staging, self.path)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        finally:
            shutil.rmtree(staging, ignore_errors=True)  # gone already when it was put in place


class OutputFile:
    """One output file checked now (not a folder, its folder writable); ``writing()`` later gives a path
    beside it to write and renames that over it when the block ends without an error."""

    def __init__(self, path, what: str = "--out"):
        self.path, self.what = Path(path), what
        if self.path.is_dir():
            raise ValueError(f"{what}: expected a file name, got the folder {self.path}")
        self.parent = _writable_parent(self.path, what)

    @contextlib.contextmanager
    def writing(self):
        fd, name = tempfile.mkstemp(dir=self.parent, prefix=f".{self.path.name}.partial-", suffix=self.path.suffix)
        os.close(fd)
        try:
            yield Path(name)
            os.replace(name, self.path)
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.remove(name)
