"""mkdocs hook: the site's home page is README.md and its protocol page hardware/PROTOCOL.md,
read at build time, so the front page has one home (README, which the repository's browsers
show) and the site never holds a stale copy. Links written for the repository root
(`docs/x.md`, `hardware/PROTOCOL.md`) are rewritten to the site's pages."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[2]
GENERATED = {"index.md": ROOT / "README.md", "protocol.md": ROOT / "hardware" / "PROTOCOL.md"}


def site_links(text: str) -> str:
    return text.replace("](docs/", "](").replace("](hardware/PROTOCOL.md)", "](protocol.md)")


def on_files(files: Files, config: Any) -> Files:
    for name, source in GENERATED.items():
        files.append(File.generated(config, name, content=site_links(source.read_text())))
    return files
