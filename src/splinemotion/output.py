"""Writing outputs so that a reader never sees a partial or mixed result.

- :func:`atomic_file`: one file through a temporary sibling and a rename, created with the
  user's umask (``mkstemp`` alone gives 0600).
- :func:`check_target`: an output path refused before any work when it cannot be written: a
  device, FIFO or socket, a symbolic link, a file where a folder is needed (or the reverse),
  a parent that is a file, a read-only folder, a name too long.
- :class:`Transaction`: a command's outputs (files and whole folders) staged beside their
  targets and renamed into place together at the end, under a lock that refuses a second
  run writing the same target; an exception, SIGINT or SIGTERM before that leaves no
  temporary file and the previous output intact.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import glob
import json
import math
import os
import shutil
import signal
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from splinemotion.errors import UserError

#: Bytes a temporary sibling's name adds to the target's (``.NAME.XXXXXXXX.tmp``).
TEMP_NAME_EXTRA = 24
#: What a run folder may hold for :class:`Transaction` to replace it as a whole.
RUN_ENTRIES = frozenset({"trajectory.npz", "report.json", "figures", "animation.gif",
                         "animation.mp4", "stream_report.json"})


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _publish_mode(path: Path, folder: bool = False) -> None:
    """The permissions ``open``/``mkdir`` would have given: 0666 (0777) minus the umask."""
    os.chmod(path, (0o777 if folder else 0o666) & ~_umask())


@contextlib.contextmanager
def atomic_file(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write; renamed to ``path`` when the block ends
    without an exception, removed otherwise."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.",
                                suffix=f".tmp{path.suffix}")
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        _publish_mode(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_savez(path: str | Path, **arrays) -> None:
    """``numpy.savez`` to ``path`` through a temporary file and a rename."""
    with atomic_file(path) as tmp, open(tmp, "wb") as handle:
        np.savez(handle, **arrays)


def atomic_write_text(path: str | Path, write) -> None:
    """``write(handle)`` into a text file at ``path`` through a temporary file and a rename."""
    with atomic_file(path) as tmp, open(tmp, "w") as handle:
        write(handle)


def _finite(value):
    """``value`` with every non-finite float as None (JSON has no NaN or infinity)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def atomic_write_json(path: str | Path, content: dict) -> None:
    """Strict JSON (non-finite numbers become null) through a temporary file."""
    text = json.dumps(_finite(content), indent=2, allow_nan=False).encode() + b"\n"
    with atomic_file(path) as tmp:
        tmp.write_bytes(text)


def check_target(path: str | Path, folder: bool = False) -> Path:
    """``path`` if an output can be written there, else a :class:`UserError` saying why
    (checked before any work, so that a bad path costs nothing)."""
    path = Path(path)
    label = "folder" if folder else "file"
    if not str(path).strip() or path.name in ("", ".", ".."):
        raise UserError(f"{path}: not a {label} name")
    if len(os.fsencode(path.name)) + TEMP_NAME_EXTRA > 255:
        raise UserError(f"{path}: file name too long ({len(os.fsencode(path.name))} bytes; "
                        f"at most {255 - TEMP_NAME_EXTRA})")
    if path.is_symlink():
        raise UserError(f"{path}: is a symbolic link; give the path it points to")
    if path.exists():
        mode = path.stat().st_mode
        if folder and not stat.S_ISDIR(mode):
            raise UserError(f"{path}: exists and is not a folder")
        if not folder and not stat.S_ISREG(mode):
            kind = "a folder" if stat.S_ISDIR(mode) else "a device, FIFO or socket"
            raise UserError(f"{path}: is {kind}, not a regular file; outputs are written "
                            "as new files")
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise UserError(f"{path}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UserError(f"{path}: cannot write in {parent} (permission denied)")
    return path


class Transaction:
    """Outputs staged beside their targets and renamed into place at :meth:`commit`.

    ``with Transaction() as out:`` then ``out.file(target)`` / ``out.folder(target)`` give the
    staged path to write instead of ``target``; leaving the block without an exception
    commits, with one removes every staged item. Each target is locked for the whole block
    (a second transaction on it is refused), checked with :func:`check_target` first; a
    folder target that exists must hold only run outputs (``RUN_ENTRIES``), since it is
    replaced as a whole.
    """

    def __init__(self) -> None:
        self._staged: list[tuple[Path, Path, bool]] = []  # (staged, target, folder)
        self._locks: list[tuple[Path, int]] = []
        self._made: list[Path] = []  # parent folders created for the targets

    def __enter__(self) -> Transaction:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        try:
            if kind is None:
                self.commit()
        finally:
            self._discard()

    def file(self, target: str | Path) -> Path:
        target = self._claim(target, folder=False)
        try:
            fd, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.",
                                        suffix=f".tmp{target.suffix}")
        except OSError as exc:
            raise UserError(f"{target}: cannot write there ({exc.strerror})") from None
        os.close(fd)
        self._staged.append((Path(name), target, False))
        return Path(name)

    def folder(self, target: str | Path) -> Path:
        target = self._claim(target, folder=True)
        if target.exists():
            foreign = sorted(p.name for p in target.iterdir() if p.name not in RUN_ENTRIES)
            if foreign:
                raise UserError(f"{target}: holds {foreign[0]!r}, which a run does not write; "
                                "a run replaces its output folder as a whole: give an empty "
                                "or new folder, or a previous run's")
        try:
            staged = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.",
                                           suffix=".tmp"))
        except OSError as exc:
            raise UserError(f"{target}: cannot write there ({exc.strerror})") from None
        self._staged.append((staged, target, True))
        return staged

    def _claim(self, target: str | Path, folder: bool) -> Path:
        target = check_target(target, folder).absolute()
        if any(t == target for _, t, _ in self._staged):
            raise UserError(f"{target}: named twice as an output")
        missing = [p for p in (target.parent, *target.parent.parents) if not p.exists()]
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            self._made += missing
            self._lock(target)
        except OSError as exc:
            raise UserError(f"{target}: cannot write there ({exc.strerror})") from None
        return target

    def _lock(self, target: Path) -> None:
        """An exclusive ``flock`` on ``.NAME.lock`` beside ``target``; the file is removed
        on release, so a lock is retried when its file was replaced meanwhile."""
        path = target.with_name(f".{target.name}.lock")
        while True:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EAGAIN, errno.EACCES):
                    raise UserError(f"{target}: in use by another splinemotion run "
                                    "(wait for it to finish)") from None
                raise
            try:
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                self._locks.append((path, fd))
                return
            os.close(fd)

    def _unlock(self) -> None:
        for path, fd in self._locks:
            path.unlink(missing_ok=True)
            os.close(fd)
        self._locks.clear()

    def commit(self) -> None:
        """Rename every staged item into place (signals held until the last rename)."""
        held = {signal.SIGINT, signal.SIGTERM}
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, held)
        try:
            for staged, target, folder in self._staged:
                _publish_mode(staged, folder)
                if folder:
                    _replace_folder(staged, target)
                else:
                    os.replace(staged, target)
            self._staged.clear()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)

    def _discard(self) -> None:
        """Remove what was staged and not committed, and the folders made for it."""
        if not self._staged:
            self._made.clear()
        for staged, _, folder in self._staged:
            if folder:
                shutil.rmtree(staged, ignore_errors=True)
            else:
                staged.unlink(missing_ok=True)
        self._staged.clear()
        self._unlock()
        for made in self._made:  # deepest first
            with contextlib.suppress(OSError):
                made.rmdir()
        self._made.clear()


def _replace_folder(staged: Path, target: Path) -> None:
    """``staged`` renamed to ``target``; a previous ``target`` moved aside first, then
    removed (were the process killed in between, it stays whole as ``.NAME.*.old``)."""
    if not target.exists():
        os.replace(staged, target)
        return
    old = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".old"))
    os.rmdir(old)
    os.replace(target, old)
    os.replace(staged, target)
    shutil.rmtree(old, ignore_errors=True)


def remove_stale(folder: Path) -> list[Path]:
    """Remove what transactions in ``folder`` left when their process was killed (staged
    ``.NAME.*.tmp`` items and ``.NAME.lock`` files no process holds); returns them."""
    removed: list[Path] = []
    for lock in sorted(folder.glob(".*.lock")) if folder.is_dir() else []:
        fd = os.open(lock, os.O_RDWR)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue  # held: a live transaction
        try:
            for staged in folder.glob(f".{glob.escape(lock.name[1:-5])}.*.tmp*"):
                if staged.is_dir():
                    shutil.rmtree(staged, ignore_errors=True)
                else:
                    staged.unlink(missing_ok=True)
                removed.append(staged)
            lock.unlink(missing_ok=True)
            removed.append(lock)
        finally:
            os.close(fd)
    return removed
