"""The shipped configuration files (package data) and the one way every command finds one.

A file the user names is taken as given when it exists (relative to the working directory);
otherwise the shipped file of that name is used, so `--config configs/paper.yaml`,
`--config paper.yaml` and `--config paper` all work from any directory once the package is
installed. Paths written inside a YAML file resolve against that file's directory
(`configs.schema.RelPath`).
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from configs.compiled_cache import use_source_keyed_cache
from configs.schema import ConfigError

use_source_keyed_cache()  # before any compiled kernel is loaded (configs/compiled_cache.py)
CONFIG_DIR = Path(str(files(__name__)))
SUFFIXES = (".yaml", ".yml")


def packaged(relative: str) -> Path:
    """A shipped file, e.g. packaged("scenarios/nominal.yaml")."""
    return CONFIG_DIR / relative


def packaged_names(subdir: str = "") -> list[str]:
    """The names of the shipped YAML files in `subdir` (without suffix)."""
    return sorted(p.stem for p in (CONFIG_DIR / subdir).glob("*.yaml"))


def shipped_files() -> list[str]:
    """Every shipped YAML file, relative to configs/ and without suffix (train/ppo, ...)."""
    return sorted(str(p.relative_to(CONFIG_DIR).with_suffix("")) for p in CONFIG_DIR.rglob("*.yaml"))


def find_config(given: str | Path, subdir: str = "", option: str = "--config") -> Path:
    """The file a user means by `given`: the path itself if it exists, else the shipped file
    of that name (a leading "configs/" and the suffix may be omitted; a bare name is looked
    up in `subdir` and then anywhere under configs/ if it is unique there)."""
    path = Path(given).expanduser()
    if path.is_file():
        return path
    name = Path(*path.parts[1:]) if path.parts[:1] == ("configs",) else path
    candidates = [CONFIG_DIR / name, CONFIG_DIR / subdir / name]
    if path.suffix not in SUFFIXES:
        candidates += [c.with_name(c.name + s) for c in list(candidates) for s in SUFFIXES]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    if len(name.parts) == 1:  # a bare name: anywhere under configs/, if only one file has it
        bare = name.name[: -len(name.suffix)] if name.suffix in SUFFIXES else name.name
        matches = [f for f in shipped_files() if Path(f).name == bare]
        if len(matches) == 1:
            return CONFIG_DIR / f"{matches[0]}.yaml"
    raise ConfigError(f"{option} {given}: file not found (shipped: {', '.join(shipped_files())})")
