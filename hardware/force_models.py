"""Which force models a deploy uses. It looks and never trains: training on the side would
stall the start of a deploy for seconds and hide which models drive the prototype."""

from __future__ import annotations

from pathlib import Path

from agents.project_config import ProjectConfig
from configs.schema import ConfigError

MAKE_HINT = (
    "train a real foot's with `ankle sensing train` and pass --force-models DIR, or make the "
    "emulator's simulated-foot models once with `ankle emulate --make-force-models`"
)


def _complete(model_dir: Path) -> bool:
    return all((model_dir / module / "weights.npz").is_file() for module in ("rear", "fore"))


SIMULATED_FOOT = "the simulated foot's cache"


def force_model_dir(
    cfg: ProjectConfig, given: Path | None = None, bundle: Path | None = None
) -> tuple[Path, str]:
    """The force models (a dir with rear/ and fore/) and where they came from: given, else the
    policy bundle's own, else the configuration's, else the simulated-foot models already made
    for this foot (`SIMULATED_FOOT`: right for the emulator; a real foot needs its own).
    Missing ones are a ConfigError naming how to make them."""
    from envs.force_sensing import default_force_model_dir

    if given is not None:
        source, model_dir = "--force-models", Path(given)
    elif bundle is not None and _complete(bundle / "force_model"):
        return bundle / "force_model", "the policy bundle's"
    elif cfg.env.observation.force_model_dir is not None:
        source, model_dir = "env.observation.force_model_dir", Path(cfg.env.observation.force_model_dir)
    else:
        source = SIMULATED_FOOT
        model_dir = default_force_model_dir(cfg, cfg.sensing.foot, cfg.sensing.force_model)
    if not _complete(model_dir):
        raise ConfigError(
            f"force models ({source}) {model_dir}: no rear/ and fore/ models there; {MAKE_HINT}"
        )
    return model_dir, source


def make_simulated_force_models(cfg: ProjectConfig) -> Path:
    """Train (once; cached) the simulated foot's force models the emulator's stream needs."""
    from envs.force_sensing import default_force_models

    return default_force_models(cfg, cfg.sensing.foot, cfg.sensing.force_model)
