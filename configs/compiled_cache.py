"""numba's on-disk cache, kept in a folder named by a digest of the project's sources.

numba invalidates a cached function when its own file changes, not when a function it calls
from another module does (numba's documented limit). After an update, the environment's cached
step kernel would go on running the old schedule or observation code it had inlined, and give
other results than a fresh checkout. Keyed by every source file, a change anywhere starts a
new cache. A NUMBA_CACHE_DIR the user set is left alone.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

PACKAGES = ("configs", "sensing", "envs", "agents", "hardware", "ankle")
ROOT = Path(__file__).resolve().parents[1]


def source_digest(root: Path = ROOT) -> str:
    """A digest of every .py file of the project's packages under `root` (path and content)."""
    digest = hashlib.sha256()
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def cache_dir(root: Path = ROOT) -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "semi-active-ankle" / "numba" / source_digest(root)


def use_source_keyed_cache() -> None:
    """Point numba's cache at `cache_dir()` unless NUMBA_CACHE_DIR is set (before numba reads it,
    or in its config if it was imported first)."""
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    folder = str(cache_dir())
    os.environ["NUMBA_CACHE_DIR"] = folder
    config = sys.modules.get("numba.core.config")
    if config is not None:
        config.CACHE_DIR = folder
