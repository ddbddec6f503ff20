"""Directories replaced whole: checkpoints and policy bundles survive a kill at any instant.

A directory is written as NAME.tmp/, every file and the directory are fsynced, and a
completion marker (COMPLETE, holding the step it was written at and the swap's id) is written
last. Only then is it swapped in for NAME/: in one atomic exchange where the kernel offers
renameat2 (RENAME_EXCHANGE), else by two renames (NAME -> NAME.old, NAME.tmp -> NAME), the
swap's id first written into NAME as SWAPPING (into an empty NAME.old when there is no NAME
yet). A kill between the renames leaves no NAME but NAME.old and NAME.tmp carrying the same
id; `complete_dir` then reads NAME.tmp, so a reader never sees "nothing" and never sees half a
directory. A sibling without that proof (a hand-made backup NAME.old, a copy) never stands in
for NAME, whatever step it claims, and is removed only when the two renames need its name.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import json
import os
import shutil
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from configs.schema import ConfigError
from configs.untrusted import open_for_writing, read_json_file

MARKER = "COMPLETE"
SWAPPING = "SWAPPING"  # in NAME during a two-rename swap: the id of the swap moving it to NAME.old
MAX_MARKER_BYTES = 4096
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
        with open_for_writing(tmp) as f:  # a link planted at NAME.tmp is not written through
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


def _marker(path: Path) -> dict | None:
    """A complete directory's marker ({"step", "swap"}); None for a missing or partial one."""
    try:
        marker = read_json_file(path / MARKER, str(path / MARKER), MAX_MARKER_BYTES)
        int(marker["step"])
    except (ConfigError, KeyError, TypeError, ValueError, OverflowError):
        return None
    return marker


def marker_step(path: Path) -> int | None:
    """The step a complete directory was written at; None for a missing or partial one."""
    marker = _marker(path)
    return None if marker is None else int(marker["step"])


def swap_survivor(final: Path) -> Path | None:
    """After a kill between the two renames of a swap of `final`: NAME.tmp, the new directory,
    when NAME is gone and NAME.old holds the SWAPPING id that NAME.tmp's marker carries; else None."""
    _, tmp, old = siblings(final)
    if final.exists():
        return None
    marker = _marker(tmp)
    try:
        moving = (old / SWAPPING).read_text(encoding="ascii", errors="replace")[:64].strip()
    except OSError:
        return None
    return tmp if marker is not None and moving and marker.get("swap") == moving else None


def complete_dir(final: Path) -> Path | None:
    """NAME if it is complete, else the new half of an interrupted swap of NAME (see
    `swap_survivor`), else None. Reads only."""
    if _marker(final) is not None:
        return final
    return swap_survivor(final)


def settle(final: Path) -> Path | None:
    """Before writing again: finish an interrupted swap (its new half becomes NAME) and remove
    our leftovers (NAME.tmp, a NAME.old of ours); returns NAME, or None when nothing complete
    exists. A NAME.old that no swap of ours made (a hand-made backup) is left alone."""
    survivor = swap_survivor(final)
    _, tmp, old = siblings(final)
    if survivor is not None:
        survivor.rename(final)
        _fsync_path(final.parent)
    shutil.rmtree(tmp, ignore_errors=True)
    if (old / SWAPPING).is_file():
        shutil.rmtree(old, ignore_errors=True)
    (final / SWAPPING).unlink(missing_ok=True)
    return final if _marker(final) is not None else None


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
    swap_id = str((_marker(tmp) or {}).get("swap", ""))
    ours = not old.exists() or (old / SWAPPING).is_file()  # else a NAME.old no swap made (a backup)
    if final.exists():
        shutil.rmtree(old, ignore_errors=True)  # the two renames need the name, whoever made it
        write_file(final / SWAPPING, swap_id)  # NAME.old will prove it is this swap's
        rename(final, old)
    elif ours:  # the first write: an empty NAME.old holds the proof alone
        shutil.rmtree(old, ignore_errors=True)
        old.mkdir()
        write_file(old / SWAPPING, swap_id)
    # else: a first write beside a backup named NAME.old keeps it, unproven (a kill before the
    # rename below leaves no NAME, as a kill before the write would)
    _fsync_path(final.parent)
    rename(tmp, final)
    _fsync_path(final.parent)
    if (old / SWAPPING).is_file():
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
        marker.write_text(json.dumps({"step": int(step), "swap": uuid.uuid4().hex}))
        _fsync_path(marker)
        _fsync_path(tmp)
        swap_in(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
