"""numba's cache is keyed by the project's sources (configs/compiled_cache.py)."""

from __future__ import annotations

import os
import subprocess
import sys

from configs.compiled_cache import PACKAGES, cache_dir, source_digest
from tests.conftest import ROOT


def test_a_change_in_any_source_file_starts_a_new_cache(tmp_path):
    for package in PACKAGES:
        (tmp_path / package).mkdir()
        (tmp_path / package / "module.py").write_text("x = 1\n")
    before = source_digest(tmp_path)
    assert source_digest(tmp_path) == before
    (tmp_path / "envs" / "module.py").write_text("x = 2\n")  # a callee another module inlines
    assert source_digest(tmp_path) != before


def test_importing_the_project_points_numba_at_the_keyed_cache():
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    code = "import numba, envs.schedule; print(numba.config.CACHE_DIR)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == str(cache_dir())
    env["NUMBA_CACHE_DIR"] = "/tmp/mine"  # the user's own setting wins
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env)
    assert out.stdout.strip() == "/tmp/mine"
