"""A run's files as one set: written together in a staging folder, moved into ``--out`` together.

Every command writes its files through a :class:`ResultSet`::

    with ResultSet(out, "feedback_summary.json") as rs:   # --out checked writable here
        sol = simulate(...)                                # compute
        write_csv(frame, rs.path("feedback.csv"))          # into the staging folder
        rs.summary = summ                                  # the set's manifest
    # here the set is in ``out``; on an exception nothing in ``out`` changed

How the set is moved in, and why a reader never sees a mixed set:

1. The files are written into ``out/.run-<pid>-<random>/``, a folder inside ``out`` and so on
   its file system, which makes each later move a rename. Its name carries the writing
   process's id: a later run removes the ``.run-*`` folders (and the ``.<name>.<pid>.*.tmp``
   files of :func:`rail_ocp.io.files.write_atomic`) whose process is dead.
2. The move holds an exclusive ``flock`` on the ``out`` folder itself, so two runs into one
   folder move their sets one after the other, never interleaved; the kernel drops the lock
   when its process dies, so a killed run cannot leave a stale lock (and no lock file is left
   in ``out``).
3. Under the lock: the old summary is removed first (from then on the folder holds no
   summary, i.e. no complete set); each new file is renamed into place; the files the old
   summary listed that the new set lacks are removed; the new summary, listing every file of
   the set with its SHA-256 digest, is renamed in last.

So at every instant the summary in ``out``, if there is one, names exactly the files beside it
and their digests (:func:`verify_set` checks them); a run killed during the move leaves no
summary, never an old summary beside new files. The alternative, a symbolic link swapped onto
a new folder, is atomic for the whole folder but would turn ``out`` (or each command's files)
into links, which surprises users and tools; renames keep ``out`` a plain folder.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
import shutil
import tempfile
from pathlib import Path
from types import TracebackType
from typing import Any

from rail_ocp.errors import SettingsError
from rail_ocp.io.files import clean_json, write_json

__all__ = ["ResultSet", "check_out", "clean_stale", "digest", "verify_set"]

_RUN_PREFIX = ".run-"
_STALE = re.compile(r"^\.run-(\d+)-|^\..+\.(\d+)\.[^.]+\.tmp$")


def digest(path: Path) -> str:
    """SHA-256 of a file's bytes, in hex."""
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def clean_stale(out: Path) -> list[Path]:
    """Remove the staging folders and temporary files in ``out`` whose writing process is dead.

    Returns the paths removed.
    """
    removed = []
    out = Path(out)
    if not out.is_dir():
        return removed
    for entry in out.iterdir():
        match = _STALE.match(entry.name)
        if match is None:
            continue
        pid = int(match.group(1) or match.group(2))
        if _alive(pid):
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)
        removed.append(entry)
    return removed


def verify_set(out: Path, summary_name: str) -> dict[str, str]:
    """The files a summary in ``out`` lists, checked against their digests.

    Raises
    ------
    SettingsError
        When a listed file is missing or its bytes differ from the summary's digest.
    """
    out = Path(out)
    files = json.loads((out / summary_name).read_text()).get("files", {})
    for name, expected in files.items():
        path = out / name
        if not path.is_file():
            raise SettingsError(f"{out}: {summary_name} lists {name}, which is missing")
        if digest(path) != expected:
            raise SettingsError(f"{out}: {name} is not the file {summary_name} was written with")
    return files


class ResultSet:
    """The files of one run, moved into ``out`` as a set when the ``with`` block succeeds.

    Parameters
    ----------
    out
        The output folder (``--out``); created if missing. Checked writable on entry, before
        any computing.
    summary_name
        The summary's file name inside ``out``. It is written last, with a ``files`` entry
        mapping every other file of the set (relative to ``out``) to its SHA-256 digest.
        Set :attr:`summary` to the summary's content, or write the file into the staging
        folder yourself (it is then read back and given the ``files`` entry).
    """

    def __init__(self, out: Path, summary_name: str) -> None:
        self.out = Path(out)
        self.summary_name = summary_name
        self.summary: dict[str, Any] | None = None
        self.staging: Path | None = None
        self.written: list[Path] = []
        self._made_out = False

    def __enter__(self) -> ResultSet:
        out = self.out
        _refuse_file(out)
        try:
            self._made_out = not out.exists()
            out.mkdir(parents=True, exist_ok=True)
            clean_stale(out)
            self.staging = Path(tempfile.mkdtemp(prefix=f"{_RUN_PREFIX}{os.getpid()}-", dir=out))
        except OSError as exc:
            raise SettingsError(f"--out {out} is not a writable directory: {exc.strerror or exc}") from None
        return self

    def path(self, name: str) -> Path:
        """Where to write the file ``name`` of the set (inside the staging folder)."""
        if self.staging is None:
            raise RuntimeError("ResultSet.path() outside its with block")
        return self.staging / name

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        try:
            if exc_type is None:
                self._commit()
        finally:
            if self.staging is not None:
                shutil.rmtree(self.staging, ignore_errors=True)
            if exc_type is not None and self._made_out:
                with contextlib.suppress(OSError):
                    self.out.rmdir()  # only if still empty

    def _commit(self) -> None:
        assert self.staging is not None
        staged_summary = self.staging / self.summary_name
        summary = self.summary
        if summary is None and staged_summary.is_file():
            summary = json.loads(staged_summary.read_text())
        names = sorted(
            p.relative_to(self.staging).as_posix()
            for p in self.staging.rglob("*")
            if p.is_file() and p != staged_summary
        )
        files = {name: digest(self.staging / name) for name in names}
        write_json({**clean_json(summary or {}), "files": files}, staged_summary)
        fd = os.open(self.out, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            target_summary = self.out / self.summary_name
            old = _listed(target_summary)
            target_summary.unlink(missing_ok=True)
            for name in names:
                target = self.out / name
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(self.staging / name, target)
            for name in old - set(names) - {self.summary_name}:
                with contextlib.suppress(OSError):
                    (self.out / name).unlink()
            os.replace(staged_summary, target_summary)
            os.fsync(fd)
        finally:
            os.close(fd)  # releases the lock
        self.written = [self.out / name for name in names] + [self.out / self.summary_name]


def _refuse_file(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise SettingsError(f"--out {out} exists and is not a directory")


def check_out(out: Path) -> None:
    """Refuse an output folder that is a file or cannot be written, before any computing
    (for commands that write their files one by one, such as a resumable sweep)."""
    _refuse_file(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=out).close()
    except OSError as exc:
        raise SettingsError(f"--out {out} is not a writable directory: {exc.strerror or exc}") from None


def _listed(summary: Path) -> set[str]:
    """The files an existing summary lists (none if it is absent or unreadable)."""
    try:
        files = json.loads(summary.read_text()).get("files", {})
    except (OSError, ValueError, AttributeError):
        return set()
    if not isinstance(files, dict):
        return set()
    # only plain relative names inside the folder
    return {
        n for n in files if isinstance(n, str) and not Path(n).is_absolute() and ".." not in Path(n).parts
    }
