"""Content hashes for on-disk caches (the oracle's pretraining plans, compare's units): a
cache entry is valid exactly when everything it was computed from is unchanged."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# The code that simulator runs and controller commands come from.
SIMULATION_SOURCES = ("envs", "sensing", "agents/oracle.py", "agents/controllers.py", "agents/phase.py",
                      "agents/rollout.py", "agents/scenarios.py", "agents/registry.py", "agents/policy.py",
                      "agents/numpy_policy.py", "agents/bundle.py")


def tree_digest(entries: tuple[str, ...], root: Path = ROOT) -> str:
    """Hash of the files under each entry (a file, or a folder's files recursively), names
    included, in a fixed order."""
    h = hashlib.sha256()
    for entry in entries:
        path = root / entry
        files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
        for f in files:
            if "__pycache__" in f.parts:
                continue
            h.update(f.relative_to(root).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def json_digest(content: object) -> str:
    """Hash of a JSON-able value (keys sorted), 20 hex digits."""
    return hashlib.sha256(json.dumps(content, sort_keys=True, default=str).encode()).hexdigest()[:20]
