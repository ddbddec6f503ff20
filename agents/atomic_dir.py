"""Directories replaced whole: checkpoints and policy bundles survive a kill at any instant.

A directory is written as NAME.tmp/, every file and the directory are fsynced, and a
completion marker (COMPLETE, holding the step it was written at) is written last. Only then is
it swapped in for NAME/: in one atomic exchange where the kernel offers renameat2
(RENAME_EXCHANGE), else by two renames (NAME -> NAME.old, NAME.tmp -> NAME). A kill between
those leaves NAME.old and NAME.tmp, both complete; `newest_complete` picks the one with the
higher step, so a reader never sees "nothing" and never sees half a directory.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import json
import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

MARKER = "COMPLETE"
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_tree(root: Path) -> None:
    """fsync every file and directory under `root` (and `root`), deepest first."""
    for dirpath, _, files in os.walk(root, topdown=False):
        for name in files:
            _fsync_path(Path(dirpath) / name)
        _fsync_path(Path(dirpath))


def write_file(path: Path, text: str) -> None:
    """Replace a small text file atomically: written beside it, fsynced, renamed over it."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with tmp.open("w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)  # a failed write (a full disk, a directory at `path`) leaves nothing
        raise
    _fsync_path(path.parent)


def siblings(final: Path) -> tuple[Path, Path, Path]:
    """NAME, NAME.tmp and NAME.old next to each other."""
    return final, final.with_name(final.name + ".tmp"), final.with_name(final.name + ".old")


def marker_step(path: Path) -> int | None:
    """The step a complete directory was written at; None for a missing or partial one."""
    marker = path / MARKER
    try:
        return int(json.loads(marker.read_text())["step"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def newest_complete(final: Path) -> Path | None:
    """Of NAME, NAME.tmp and NAME.old, the complete one written at the highest step (NAME
    first among equals); None when there is none. Reads only."""
    best: tuple[int, Path] | None = None
    for candidate in siblings(final):
        step = marker_step(candidate)
        if step is not None and (best is None or step > best[0]):
            best = (step, candidate)
    return None if best is None else best[1]


def settle(final: Path) -> Path | None:
    """Before writing again: move the newest complete directory to NAME and remove the rest
    (after a kill mid-swap); returns NAME, or None when nothing complete exists."""
    newest = newest_complete(final)
    if newest is not None and newest != final:
        shutil.rmtree(final, ignore_errors=True)
        newest.rename(final)
        _fsync_path(final.parent)
    for other in siblings(final)[1:]:
        shutil.rmtree(other, ignore_errors=True)
    return final if newest is not None else None


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two paths (Linux renameat2); False where the call is unavailable."""
    libc_name = ctypes.util.find_library("c")
    if libc_name is None:
        return False
    libc = ctypes.CDLL(libc_name, use_errno=True)
    if not hasattr(libc, "renameat2"):
        return False
    rc = libc.renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    return rc == 0


def swap_in(
    tmp: Path,
    final: Path,
    rename: Callable[[Path, Path], None] = os.rename,
    exchange: Callable[[Path, Path], bool] = _exchange,
) -> None:
    """Put the complete directory `tmp` at `final` (see the module docstring). `exchange` and
    `rename` are the two ways; tests replace them to kill the fallback half-way."""
    _, _, old = siblings(final)
    if final.exists() and exchange(tmp, final):
        _fsync_path(final.parent)
        shutil.rmtree(tmp)  # now the previous directory
        return
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        rename(final, old)
        _fsync_path(final.parent)
    rename(tmp, final)
    _fsync_path(final.parent)
    shutil.rmtree(old, ignore_errors=True)


@contextmanager
def write_dir(final: Path, step: int) -> Iterator[Path]:
    """Yield an empty NAME.tmp/ to fill; on success fsync it, mark it complete at `step` and
    swap it in; on any failure (or Ctrl-C) remove it and re-raise, leaving NAME as it was."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    settle(final)
    _, tmp, _ = siblings(final)
    tmp.mkdir()
    try:
        yield tmp
        fsync_tree(tmp)
        marker = tmp / MARKER
        marker.write_text(json.dumps({"step": int(step)}))
        _fsync_path(marker)
        _fsync_path(tmp)
        swap_in(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
