"""Shared fixtures: the paper's configuration, loaded once; the quick force-model configuration
and a deployer over two pseudo-terminals for the hardware tests; under CI=true a skip is a
failure."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Generator, Iterator
from pathlib import Path
from typing import Any

import pytest

from agents.project_config import ProjectConfig, load_config

ROOT = Path(__file__).resolve().parents[1]
PAPER_YAML = ROOT / "configs" / "paper.yaml"
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
# Files whose tests hold the wall clock to account (deploy loops at 100 Hz-1 kHz, watchdogs,
# paused sweep workers): `make test` runs them on their own after the rest, which
# it spreads over two workers, so that no other test takes their core.
REALTIME_FILES = frozenset({
    "test_hardware.py", "test_deploy_faults.py", "test_deploy_latency.py", "test_deploy_tare.py",
    "test_simavr.py", "test_simavr_plant.py", "test_web_view.py", "test_run_lock.py",
})


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.name in REALTIME_FILES:
            item.add_marker(pytest.mark.realtime)
QUICK_FORCE_MODEL = ["sensing.force_model.epochs=50"]  # ~10 s to train once, then cached


@pytest.fixture()
def paper_cfg() -> ProjectConfig:
    return load_config(PAPER_YAML)


@pytest.fixture(scope="module")
def quick_cfg() -> ProjectConfig:
    """The paper's configuration with the quick force-model recipe, its simulated-foot models
    made (once; cached) before any clock runs: a deploy only looks them up."""
    from hardware.force_models import make_simulated_force_models

    cfg = load_config(PAPER_YAML, QUICK_FORCE_MODEL)
    make_simulated_force_models(cfg)
    return cfg


@contextlib.contextmanager
def pty_deployer(
    cfg: ProjectConfig, hw: Any, controller: Any, log_path: Path, pipeline_args: tuple = (),
    **deployer_kwargs: Any,
) -> Iterator[tuple]:
    """A Deployer on the configuration's simulated-foot models, its sensor and servo links
    connected to two pseudo-terminals: yields (deployer, sensor pty, servo pty, links) and
    closes the log, the links and the ptys however the block ends. `pipeline_args` (tare
    config, rate) go to SensingPipeline.load after the stance, `deployer_kwargs` to Deployer."""
    from hardware.cycle_log import CycleLog
    from hardware.deploy import Deployer
    from hardware.emulator import PseudoTerminal
    from hardware.force_models import force_model_dir
    from hardware.link import SerialLink
    from sensing.pipeline import SensingPipeline

    model_dir, _ = force_model_dir(cfg)
    stance = cfg.sensing.stance
    pipeline = SensingPipeline.load(model_dir / "rear", model_dir / "fore", stance, *pipeline_args)
    sensor, servo = PseudoTerminal(), PseudoTerminal()
    links = [SerialLink(p.name, 115200, hw.link) for p in (sensor, servo)]
    try:
        with links[0], links[1], CycleLog(log_path, hw.log_flush_every) as log:
            deployer = Deployer(cfg, hw, controller, pipeline, *links, log, **deployer_kwargs)
            yield deployer, sensor, servo, links
    finally:
        sensor.close()
        servo.close()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> Generator:
    """CI installs every system package a test needs, so there a skip means a broken set-up."""
    outcome = yield
    report = outcome.get_result()
    if IN_CI and report.skipped and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        report.longrepr = f"skipped under CI=true (CI must provide what this test needs): {report.longrepr}"
