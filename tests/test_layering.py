"""The layering rule of docs/architecture.md: configs (the shared foundation) imports nothing
of ours, sensing only configs, envs sensing, agents envs, hardware agents, and the command
layer (ankle) any of them; nothing imports ankle. Checked on the source's import statements."""

from __future__ import annotations

import ast

import pytest

from tests.conftest import ROOT

ALLOWED = {
    "configs": set(),
    "sensing": {"configs"},
    "envs": {"configs", "sensing"},
    "agents": {"configs", "envs", "sensing"},
    "hardware": {"configs", "envs", "sensing", "agents"},
    "ankle": {"configs", "envs", "sensing", "agents", "hardware"},
}


def imported_packages(path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names & set(ALLOWED)


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_point_one_way(package):
    for path in sorted((ROOT / package).rglob("*.py")):
        wrong = imported_packages(path) - ALLOWED[package] - {package}
        assert not wrong, f"{path.relative_to(ROOT)} imports {sorted(wrong)}"


def test_sensing_and_the_dynamics_do_not_import_gymnasium_sb3_or_pyserial():
    for path in [
        *(ROOT / "configs").rglob("*.py"),
        *(ROOT / "sensing").rglob("*.py"),
        ROOT / "envs" / "dynamics.py",
        ROOT / "envs" / "simulator.py",
    ]:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            mods = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else ([node.module] if isinstance(node, ast.ImportFrom) and node.module else [])
            )
            for m in mods:
                assert m.split(".")[0] not in ("gymnasium", "stable_baselines3", "serial"), (path, m)
