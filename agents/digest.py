"""Content hashes for on-disk caches (the oracle's pretraining plans, compare's units): a
cache entry is valid exactly when everything it was computed from is unchanged.

The simulation enters a key by what it does, not by its source text: `behaviour_digest` runs
the sensed-phase schedule and the rule-based map over a scenario set's first subjects and
hashes their trajectories bit for bit. A refactor that keeps the behaviour keeps the cache; any
change to the dynamics, the gait, the sensing or those controllers makes a new key. Code a
controller alone runs (the oracle's optimiser, a policy's forward pass) enters by its source.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from agents.project_config import ProjectConfig
    from envs.scenario_sets import ScenarioSet

ROOT = Path(__file__).resolve().parent.parent
# what the oracle's plans depend on beyond the simulation's behaviour: its optimiser, the
# stride loop and controllers it seeds from and runs on copies (the probes run neither the
# clock schedule nor fixed settings, nor copies), and the window its cost reads
ORACLE_SOURCES = (
    "agents/oracle.py", "agents/rollout.py", "agents/controllers.py", "agents/registry.py",
    "envs/metrics.py",
)
# what a policy's results depend on beyond its bundle: its loading, its actor, what it
# observes and what its actions command (the behaviour probes run neither of the last two)
POLICY_SOURCES = (
    "agents/policy.py", "agents/numpy_policy.py", "agents/bundle.py",
    "envs/observation.py", "envs/schedule.py",
)
PROBES = ("feedforward:sensed", "rule-based")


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


def oracle_content() -> dict:
    """The oracle's part of a cache key: its sources, and the numerical libraries whose
    optimiser and sampling it runs (scipy's differential evolution changes between releases)."""
    import numpy
    import scipy

    return {"source": tree_digest(ORACLE_SOURCES), "numpy": numpy.__version__, "scipy": scipy.__version__}


def config_content(cfg: ProjectConfig) -> dict:
    """The configuration as a cache key sees it: everything, except the sensing stack's
    settings (force-model recipes, tare) when the environment does not simulate that stack
    (gaussian sensed forces); its stance threshold stays, as the sensed phase reads it."""
    dump = cfg.model_dump(mode="json")
    if cfg.env.observation.force_sensing != "magnetometer":
        dump["sensing"] = {"stance": dump["sensing"]["stance"]}
    return dump


def simulation_content(cfg: ProjectConfig) -> dict:
    """`config_content` without what only a policy or its training reads (the env's observation
    terms, action, reward, training distribution and episode length): the key of results no
    policy shapes (the baselines, the oracle and its cloning plans), which run on a scenario
    set's own subjects and strides. The sensed forces' settings stay, as every controller's
    phase reads them."""
    dump = config_content(cfg)
    env = dump["env"]
    observed = env.pop("observation")
    for policy_only in ("action", "reward", "randomisation", "randomisation_mixture", "strides_per_episode"):
        env.pop(policy_only, None)
    env["sensing"] = {k: observed.get(k) for k in ("force_sensing", "force_model_dir")}
    return dump


def json_digest(content: object) -> str:
    """Hash of a JSON-able value (keys sorted), 20 hex digits."""
    return hashlib.sha256(json.dumps(content, sort_keys=True, default=str).encode()).hexdigest()[:20]


def behaviour_digest(cfg: ProjectConfig, scenario: ScenarioSet, subjects: int = 2) -> str:
    """Hash of the trajectories of the PROBES controllers on the scenario's first subjects
    over all its strides (see the module docstring)."""
    from agents.registry import make_controller
    from agents.scenario_runs import run_scenario

    h = hashlib.sha256()
    for spec in PROBES:
        for run in run_scenario(cfg, scenario, make_controller(spec, cfg), scenario.seed_list[:subjects]):
            h.update(run.rows.tobytes())
    return h.hexdigest()
