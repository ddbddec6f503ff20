"""Reading files a user brings (a bundle, a run directory, a dataset) so that none can hang the
reader or exhaust its memory: regular files only (a FIFO blocks forever, /dev/zero never
ends), a size limit checked on the open file before a byte is read, JSON nesting refused
before it overflows the stack, .npy headers checked before their arrays are allocated (a
header may declare 40 GB, a 2 MB zip may inflate to gigabytes), and, inside a directory, no
symlink that leads out of it. Every refusal is one `ConfigError` line naming the file.
"""

from __future__ import annotations

import json
import math
import os
import stat
import zipfile
from collections.abc import Collection
from pathlib import Path
from typing import IO, Any, TextIO

import numpy as np

from configs.schema import ConfigError

MiB = 1 << 20
MAX_JSON_BYTES = 16 * MiB  # bundle.json, state.json, ...: kilobytes
MAX_YAML_BYTES = 4 * MiB  # a configuration or dataset.yaml: kilobytes
MAX_NPY_HEADER_BYTES = 10_000  # numpy's own default limit
MAX_DIR_ENTRIES = 10_000  # a bundle holds about ten files


def _mib(n_bytes: int) -> str:
    if n_bytes >= 1024 * MiB:
        return f"{n_bytes / (1024 * MiB):.3g} GiB"
    return f"{n_bytes / MiB:.3g} MiB"


def open_regular(path: Path, source: str, max_bytes: int) -> IO[bytes]:
    """`path` opened for reading if it is a regular file of at most `max_bytes` (opened
    non-blocking, so a FIFO cannot hang the open, then checked on the open descriptor)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise ConfigError(f"{source}: unreadable: {exc.strerror or exc}") from None
    f = os.fdopen(fd, "rb")
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        f.close()
        raise ConfigError(f"{source}: not a regular file (a directory, FIFO, device, socket); refused")
    if info.st_size > max_bytes:
        f.close()
        raise ConfigError(
            f"{source}: {_mib(info.st_size)}, more than the {_mib(max_bytes)} allowed; refused unread"
        )
    os.set_blocking(fd, True)
    return f


def read_bytes(path: Path, source: str, max_bytes: int) -> bytes:
    """A regular file's bytes, at most `max_bytes` (also if it grows while read)."""
    with open_regular(path, source, max_bytes) as f:
        size = os.fstat(f.fileno()).st_size  # at most max_bytes (checked)
        data = f.read(size + 1)  # a buffer of the file's size: read(n) allocates n bytes first
        if len(data) > size:  # it grew while read (or is a /proc file that claims 0 bytes)
            data += f.read(max_bytes + 1 - len(data))
    if len(data) > max_bytes:
        raise ConfigError(f"{source}: grew past the {_mib(max_bytes)} allowed while read; refused")
    return data


def read_text(path: Path, source: str, max_bytes: int) -> str:
    """A regular UTF-8 text file of at most `max_bytes`."""
    try:
        return read_bytes(path, source, max_bytes).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{source}: not UTF-8 text (byte {exc.start})") from None


def read_json_file(path: Path, source: str, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """A JSON file a user gives (a bundle's, a checkpoint's); unreadable, too large, too deeply
    nested or not JSON is a one-line ConfigError starting with `source`."""
    text = read_text(Path(path), source, max_bytes)
    try:
        return json.loads(text)
    except RecursionError:
        raise ConfigError(f"{source}: JSON nested too deeply; refused") from None
    except ValueError as exc:
        raise ConfigError(f"{source}: unreadable: {str(exc)[:120]}") from None


def _npy_header(f: IO[bytes]) -> tuple[tuple[int, ...], bool, np.dtype]:
    major, _ = np.lib.format.read_magic(f)
    read = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
    return read(f, max_header_size=MAX_NPY_HEADER_BYTES)


def read_npz(
    path: Path, source: str, max_bytes: int, names: Collection[str] | None = None
) -> dict[str, np.ndarray]:
    """The arrays `names` (all when None) of an .npz, never more than `max_bytes` on disk nor in
    memory: each array's header is read and its declared size counted before the array is
    allocated; object arrays (which need pickle) and absent names are refused."""
    out: dict[str, np.ndarray] = {}
    total = 0
    with open_regular(Path(path), source, max_bytes) as f:
        try:
            with zipfile.ZipFile(f) as archive:
                members = {i.filename.removesuffix(".npy"): i for i in archive.infolist()}
                wanted = list(members) if names is None else list(names)
                absent = [n for n in wanted if n not in members]
                if absent:
                    raise ConfigError(f"{source}: no array {str(absent[0])[:80]}")
                for name in wanted:
                    with archive.open(members[name]) as member:
                        shape, fortran, dtype = _npy_header(member)
                        if dtype.hasobject:
                            raise ConfigError(f"{source}: array {name[:80]} holds objects (pickle); refused")
                        n_bytes = math.prod(shape) * dtype.itemsize
                        total += n_bytes
                        if total > max_bytes:
                            raise ConfigError(
                                f"{source}: array {name[:80]} declares {shape} of {dtype} "
                                f"({_mib(n_bytes)}): more than the {_mib(max_bytes)} allowed; refused"
                            )
                        buffer = bytearray(n_bytes)
                        if member.readinto(buffer) != n_bytes:
                            raise ConfigError(f"{source}: array {name[:80]} is truncated")
                        order = "F" if fortran else "C"
                        out[name] = np.frombuffer(buffer, dtype=dtype).reshape(shape, order=order)
        except ConfigError:
            raise
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, NotImplementedError) as exc:
            raise ConfigError(f"{source}: refused, not an arrays-only .npz ({str(exc)[:120]})") from None
    return out


def check_tree(root: Path, source: str) -> None:
    """Every entry under `root` is a regular file or a directory, and every symlink resolves
    inside `root`: what a reader later opens there cannot lead elsewhere (a bundle's
    config.yaml linked to /etc/..., a FIFO, a device)."""
    top = Path(root).resolve()
    seen = 0
    for dirpath, dirnames, filenames in os.walk(top):
        for name in [*dirnames, *filenames]:
            seen += 1
            if seen > MAX_DIR_ENTRIES:
                raise ConfigError(f"{source}: more than {MAX_DIR_ENTRIES} entries; refused")
            entry = Path(dirpath) / name
            if entry.is_symlink():
                try:
                    target = entry.resolve()
                except (OSError, RuntimeError):  # a loop (RuntimeError before Python 3.13)
                    loop = entry.relative_to(top)
                    raise ConfigError(f"{source}: {loop} is a symlink loop; refused") from None
                if not target.is_relative_to(top):
                    raise ConfigError(
                        f"{source}: {entry.relative_to(top)} is a symlink out of the directory "
                        f"(to {str(target)[:80]}); refused"
                    )
            mode = entry.stat().st_mode if entry.exists() else 0
            if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
                raise ConfigError(
                    f"{source}: {entry.relative_to(top)} is not a regular file or directory; refused"
                )


def open_for_writing(path: Path, append: bool = False) -> TextIO:
    """`path` opened for writing text with O_NOFOLLOW: a symlink planted at it (in a run
    directory: eval/evaluations.csv -> ~/.bashrc) is refused, not written through. Without
    `append` the file must not exist (a temporary name: removed first if left over)."""
    path = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC
    if append:
        flags |= os.O_APPEND
    else:
        path.unlink(missing_ok=True)  # removes a leftover (or a planted link), never its target
        flags |= os.O_EXCL
    try:
        fd = os.open(path, flags, 0o644)
    except OSError:
        if path.is_symlink():
            target = str(path.resolve())[:80]
            raise ConfigError(f"{path}: a symlink (to {target}); refused, not written through") from None
        raise
    return os.fdopen(fd, "a" if append else "w", newline="")
