"""Policy bundles: one directory with everything deployment needs, and no pickle anywhere.

    weights.npz         every tensor of the SB3 policy's state dict, by its state-dict name
                        (read by configs/untrusted.read_npz: arrays only, bounded, and only the
                        actor's unless load_sb3_policy rebuilds the whole policy)
    bundle.json         format version, algorithm, the architecture (the SB3 policy's
                        constructor arguments as plain values, and the deterministic actor as
                        operations, agents/numpy_policy.py), observation names and their
                        configuration, the action definition, force sensing (and the force
                        model files, copied into force_model/ when used), version and commit
    normalisation.json  observation mean, variance, clip and epsilon of VecNormalize (or null)
    config.yaml         the full project configuration the policy was trained with
    COMPLETE            written last (agents/atomic_dir.py): the bundle is whole

A bundle replaces its predecessor atomically. `load_bundle` gives the numpy actor that
`ankle compare`, `ankle simulate` and `ankle deploy` run; `load_sb3_policy` rebuilds the
Stable-Baselines3 policy itself for users who want torch:

    from agents.bundle import load_sb3_policy
    policy = load_sb3_policy("runs/train/ppo/best")   # an SB3 BasePolicy, eval mode
    action, _ = policy.predict(normalised_obs, deterministic=True)

(observations normalised as normalisation.json says, which `PolicyController` does).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import ValidationError

from agents.atomic_dir import complete_dir, marker_step, siblings, write_dir
from agents.numpy_policy import NumpyActor, actor_ops
from agents.project_config import ProjectConfig
from configs.loader import dump_config, format_validation_error
from configs.schema import ConfigError, positive_number, short_repr
from configs.untrusted import MiB, check_tree, read_json_file, read_npz
from envs.env_config import ActionConfig, ObservationConfig, PhaseEstimateConfig
from envs.observation import observation_names

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.policies import BasePolicy
    from stable_baselines3.common.vec_env import VecNormalize

BUNDLE_FORMAT = 2
MAX_WEIGHTS_BYTES = 64 * MiB  # an MLP policy's state dict is a few MB
N_PROBES = 16  # random observations the actor must answer finitely at load, beside 0 and +-clip
# Classes a bundle's architecture may name, by constructor argument (nothing else is built).
ALLOWED_CLASSES = {
    "activation_fn": ("torch.nn", {"Tanh", "ReLU", "ELU", "LeakyReLU", "Hardtanh"}),
    "optimizer_class": ("torch.optim", {"Adam", "AdamW", "SGD", "RMSprop"}),
    "features_extractor_class": ("stable_baselines3.common.torch_layers", {"FlattenExtractor"}),
}
SPACES = ("observation_space", "action_space")


def git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).parent,
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        )
        return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def project_version() -> str:
    try:
        return metadata.version("semi-active-ankle")
    except metadata.PackageNotFoundError:
        return "unknown"


def normalisation_of(vecnormalize: VecNormalize | None) -> dict | None:
    """VecNormalize's observation statistics as plain numbers."""
    if vecnormalize is None or not vecnormalize.norm_obs:
        return None
    rms = vecnormalize.obs_rms
    return {
        "mean": rms.mean.tolist(),
        "var": rms.var.tolist(),
        "clip_obs": float(vecnormalize.clip_obs),
        "epsilon": float(vecnormalize.epsilon),
    }


def _box_json(space: Any) -> dict:
    return {
        "low": np.asarray(space.low).tolist(),
        "high": np.asarray(space.high).tolist(),
        "shape": list(space.shape),
        "dtype": str(space.dtype),
    }


def architecture_of(policy: BasePolicy, algorithm: str) -> dict:
    """The policy's constructor arguments as JSON values and its actor as operations."""
    params = {}
    for key, value in policy._get_constructor_parameters().items():
        if key == "lr_schedule":  # training-only; a constant stands in when rebuilding
            continue
        if key in SPACES:
            params[key] = _box_json(value)
        elif key in ALLOWED_CLASSES:
            module, names = ALLOWED_CLASSES[key]
            if value.__name__ not in names or not value.__module__.startswith(module):
                raise ConfigError(f"policy_kwargs.{key}={value.__name__}: bundles support {sorted(names)}")
            params[key] = value.__name__
        else:
            params[key] = value
    ops, squash = actor_ops(policy, algorithm)
    return {"policy_class": type(policy).__name__, "constructor": params, "actor_ops": ops, "squash": squash}


def policy_interface(cfg: ProjectConfig) -> dict:
    """What a policy under `cfg` observes and what its actions command, as bundle.json
    records them and `PolicyController` reads them."""
    obs = cfg.env.observation
    action = {
        "low": -1.0,
        "high": 1.0,
        "servo_min_deg": cfg.servo.min_deg,
        "servo_max_deg": cfg.servo.max_deg,
        "config": cfg.env.action.model_dump(mode="json"),  # absolute or residual, filter
    }
    observed = {"names": observation_names(obs), "config": obs.model_dump(mode="json")}
    return {"observation": observed, "action": action}


def bundle_info(cfg: ProjectConfig, algorithm: str, policy: BasePolicy) -> dict:
    """bundle.json's content: what the policy observes and commands, how it is built, and
    where it came from."""
    obs = cfg.env.observation
    interface = policy_interface(cfg)
    names = interface["observation"]["names"]
    if tuple(policy.observation_space.shape) != (len(names),):
        raise ConfigError(
            f"bundle: the policy takes observations of shape {tuple(policy.observation_space.shape)} "
            f"but env.observation gives {len(names)} entries"
        )
    return {
        "format_version": BUNDLE_FORMAT,
        "algorithm": algorithm,
        "architecture": architecture_of(policy, algorithm),
        **interface,
        # the sensed-phase estimator the observation and the residual base were made with
        "phase_estimate": cfg.controllers.phase_estimate.model_dump(mode="json"),
        "sensing": {"force_sensing": obs.force_sensing},
        "control_rate_hz": cfg.integrator.control_rate_hz,
        "project_version": project_version(),
        "commit": git_commit(),
    }


def save_bundle(
    model: BaseAlgorithm, vecnormalize: VecNormalize | None, cfg: ProjectConfig, algorithm: str, out: Path
) -> Path:
    """Write a bundle whole, then swap it in for `out` (a kill at any point leaves the old or
    the new bundle; a failure removes the half-written one)."""
    out = Path(out)
    info = bundle_info(cfg, algorithm, model.policy)
    with write_dir(out, model.num_timesteps) as tmp:
        weights = {k: v.detach().cpu().numpy() for k, v in model.policy.state_dict().items()}
        np.savez(tmp / "weights.npz", **weights)
        (tmp / "normalisation.json").write_text(json.dumps(normalisation_of(vecnormalize), indent=2))
        obs = cfg.env.observation
        if obs.force_sensing == "magnetometer":  # the sensing model the observation was made with
            from envs.force_sensing import resolve_force_model_dir

            source = resolve_force_model_dir(obs, cfg, cfg.sensing.foot, cfg.sensing.force_model)
            shutil.copytree(source, tmp / "force_model")
            info["sensing"]["force_model_dir"] = "force_model"
        (tmp / "bundle.json").write_text(json.dumps(info, indent=2))
        dump_config(cfg, tmp / "config.yaml")
    return out


@dataclass
class Bundle:
    """A loaded bundle: its directory, bundle.json, normalisation and the numpy actor."""

    path: Path
    info: dict
    normalisation: dict | None
    weights: dict[str, np.ndarray]
    actor: NumpyActor


def read_weights(path: Path, source: str, names: list[str] | None = None) -> dict[str, np.ndarray]:
    """The arrays `names` of weights.npz (all when None), bounded (MAX_WEIGHTS_BYTES on disk and
    as declared by the arrays' headers); anything needing pickle (object arrays) is refused unread."""
    try:
        weights = read_npz(path, f"policy:{source}: weights.npz", MAX_WEIGHTS_BYTES, names)
    except ConfigError as exc:
        raise ConfigError(f"{exc} (arrays only)") from None
    for name, array in weights.items():
        if array.dtype.kind in "fc" and not np.isfinite(array).all():
            raise ConfigError(f"policy:{source}: weights.npz: {name[:80]} holds NaN or infinite values")
    return weights


def bundle_dir_of(spec_arg: str) -> Path:
    """The directory a `policy:DIR` names, as `load_bundle` reads it: DIR, or after a kill in
    the middle of a swap of DIR, that swap's new DIR.tmp (no symlink in it leading out); an
    empty DIR is refused."""
    if not spec_arg.strip():
        raise ConfigError("controller policy: names no bundle directory; use policy:DIR")
    found = complete_dir(Path(spec_arg))
    if found is not None:  # its config.yaml is read before the bundle is loaded
        check_tree(found, f"policy:{spec_arg[:200]}")
    return found or Path(spec_arg)


def _bundle_path(bundle_dir: Path, source: str) -> Path:
    """The complete bundle `policy:DIR` names: DIR itself, or the new half of an interrupted
    swap of DIR (said in one line on stderr); a sibling that no swap of DIR left is never read."""
    path = complete_dir(bundle_dir)
    if path is not None and path != bundle_dir:
        print(
            f"ankle: policy:{source}: {bundle_dir.name} is missing after an interrupted swap; "
            f"reading that swap's new {path.name} (step {marker_step(path)})",
            file=sys.stderr,
        )
    if path is not None:
        return path
    if (bundle_dir / "model.zip").is_file():
        raise ConfigError(
            f"policy:{source}: a bundle of format 1 (model.zip, which loads by unpickling); "
            f"this version reads format {BUNDLE_FORMAT}: retrain or re-export it"
        )
    others = [p.name for p in siblings(bundle_dir)[1:] if marker_step(p) is not None]
    if others:  # complete_dir found no swap of DIR, so they are copies
        raise ConfigError(
            f"policy:{source}: not a complete policy bundle; {', '.join(others)} beside it is no "
            "interrupted swap of it (a copy?): name that directory itself to load it"
        )
    raise ConfigError(f"policy:{source}: not a complete policy bundle (no bundle.json and COMPLETE)")


def actor_weight_names(ops: Any) -> list[str]:
    """The arrays the actor's operations name: only these are read from weights.npz."""
    if not isinstance(ops, list) or not all(isinstance(op, list) and op for op in ops):
        raise ConfigError(
            f"bundle.json:architecture.actor_ops={short_repr(ops)}: must be a list of operations"
        )
    return [f"{op[1]}.{part}" for op in ops if op[0] == "linear" for part in ("weight", "bias")]


def probe_observations(n_observations: int, normalisation: dict | None) -> dict[str, np.ndarray]:
    """Observations the actor must answer with finite actions at load: zeros, every entry at
    +-clip (the normalised range; 1000 without normalisation) and seeded random draws in it."""
    clip = float(normalisation["clip_obs"]) if normalisation is not None else 1000.0
    ones = np.ones((1, n_observations), dtype=np.float32)
    draws = np.random.default_rng(0).uniform(-clip, clip, (N_PROBES, n_observations)).astype(np.float32)
    return {"zeros": 0.0 * ones, "all +clip": clip * ones, "all -clip": -clip * ones, "random": draws}


def check_finite_actions(
    actor: NumpyActor, n_observations: int, normalisation: dict | None, source: str
) -> None:
    """A bundle whose actor answers a probe observation with NaN or inf is refused at load."""
    for name, obs in probe_observations(n_observations, normalisation).items():
        with np.errstate(over="ignore", invalid="ignore"):  # reported below, not warned
            out = actor(obs)
        if out.shape != (obs.shape[0], actor.low.size):
            raise ConfigError(
                f"policy:{source}: bundle.json or weights.npz is malformed "
                f"({out.shape[-1]} actions out, the action space has {actor.low.size})"
            )
        if not np.isfinite(out).all():
            bad = out[~np.isfinite(out)]
            raise ConfigError(
                f"policy:{source}: the actor gives {bad.size} non-finite action(s) (e.g. {bad[0]}) "
                f"on probe observations '{name}'; refused"
            )


def load_bundle(bundle_dir: str | Path, all_weights: bool = False) -> Bundle:
    """Read a bundle (also after a kill mid-swap) with no pickle, no file out of the bundle
    and bounded sizes; only the actor's arrays unless `all_weights` (load_sb3_policy)."""
    source = str(bundle_dir)[:200]
    path = _bundle_path(Path(bundle_dir), source)
    check_tree(path, f"policy:{source}")
    info = read_json_file(path / "bundle.json", f"policy:{source}: bundle.json")
    if not isinstance(info, dict) or info.get("format_version") != BUNDLE_FORMAT:
        version = info.get("format_version") if isinstance(info, dict) else None
        raise ConfigError(
            f"policy:{source}: bundle format {str(version)[:20]}, this version reads {BUNDLE_FORMAT}"
        )
    _drop_legacy_observation_keys(info)
    check_interface(info, source)
    n_observations = len(info["observation"]["names"])
    normalisation = read_json_file(path / "normalisation.json", f"policy:{source}: normalisation.json")
    check_normalisation(normalisation, n_observations, source)
    try:
        arch = info["architecture"]
        names = None if all_weights else actor_weight_names(arch["actor_ops"])
        weights = read_weights(path / "weights.npz", source, names)
        action = arch["constructor"]["action_space"]
        actor = NumpyActor(arch["actor_ops"], weights, bool(arch["squash"]), action["low"], action["high"])
        check_finite_actions(actor, n_observations, normalisation, source)  # the layers chain, or say so here
    except ConfigError as exc:
        text = str(exc)
        raise ConfigError(text if text.startswith("policy:") else f"policy:{source}: {text}") from None
    except (KeyError, TypeError, IndexError, ValueError, AttributeError) as exc:
        what = f"{type(exc).__name__}: {str(exc)[:80]}"
        raise ConfigError(f"policy:{source}: bundle.json or weights.npz is malformed ({what})") from None
    return Bundle(path, info, normalisation, weights, actor)


# observation settings that bundles once recorded and that are now another section's: the
# time-since-heel-strike clock's threshold is the phase estimator's heel_strike_N (recorded
# in the bundle's phase_estimate, equal to it in every bundle: both were sensing.stance.contact_N)
LEGACY_OBSERVATION_KEYS = ("heel_strike_threshold_N",)


def _drop_legacy_observation_keys(info: dict) -> None:
    observation = info.get("observation")
    config = observation.get("config") if isinstance(observation, dict) else None
    if isinstance(config, dict):
        for key in LEGACY_OBSERVATION_KEYS:
            config.pop(key, None)


def check_interface(info: dict, source: str) -> None:
    """bundle.json's observation, action and phase estimator are what PolicyController reads,
    typed as the configuration's own models: a malformed one is refused here in one line,
    naming the field."""
    where = f"policy:{source}: bundle.json"
    observation = info.get("observation")
    names = observation.get("names") if isinstance(observation, dict) else None
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ConfigError(f"{where}:observation.names={short_repr(names)}: must be a list of names")
    action = info.get("action")
    if not isinstance(action, dict):
        raise ConfigError(f"{where}:action={short_repr(action)}: must be an object")
    sections = (
        ("observation.config", observation.get("config"), ObservationConfig),
        ("action.config", action.get("config", {}), ActionConfig),
        ("phase_estimate", info.get("phase_estimate", {}), PhaseEstimateConfig),
    )
    for name, value, model in sections:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}:{name}={short_repr(value)}: must be an object")
        try:
            model(**value)
        except ValidationError as err:
            raise ConfigError(format_validation_error(err, model, f"{where}:{name}")) from None


def check_normalisation(norm: Any, n_observations: int, source: str) -> None:
    """normalisation.json is null or VecNormalize's statistics for this observation: a
    malformed one is refused at load, naming the field, not met as numpy's error mid-run."""
    if norm is None:
        return
    where = f"policy:{source}: normalisation.json"
    if not isinstance(norm, dict):
        raise ConfigError(f"{where}: expected an object with mean, var, clip_obs and epsilon (or null)")
    for key in ("mean", "var"):
        values = norm.get(key)
        try:
            array = np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            array = None
        if array is None or array.shape != (n_observations,) or not np.isfinite(array).all():
            raise ConfigError(
                f"{where}:{key}={str(values)[:40]}: must be {n_observations} finite numbers, "
                "one per observation entry"
            )
        if key == "var" and (array < 0).any():
            raise ConfigError(f"{where}:var: variances must be >= 0")
    for key in ("clip_obs", "epsilon"):  # epsilon > 0: a variance of 0 must not divide by 0
        value = norm.get(key)
        if not positive_number(value):
            raise ConfigError(f"{where}:{key}={str(value)[:40]}: must be a finite number > 0")


def _space(spec: dict) -> Any:
    from gymnasium.spaces import Box

    dtype = np.dtype(spec["dtype"])
    return Box(np.asarray(spec["low"], dtype), np.asarray(spec["high"], dtype), tuple(spec["shape"]), dtype)


def load_sb3_policy(bundle_dir: str | Path) -> BasePolicy:
    """The bundle's Stable-Baselines3 policy (torch), built from bundle.json's architecture
    and loaded with weights.npz; in evaluation mode on the CPU. For plain SB3 users: its
    `predict(obs, deterministic=True)` on normalised observations gives the bundle's actions."""
    import importlib

    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.sac.policies import SACPolicy
    from stable_baselines3.td3.policies import TD3Policy

    bundle = load_bundle(bundle_dir, all_weights=True)
    arch = bundle.info["architecture"]
    classes = {"ActorCriticPolicy": ActorCriticPolicy, "SACPolicy": SACPolicy, "TD3Policy": TD3Policy}
    if arch["policy_class"] not in classes:
        raise ConfigError(f"policy:{bundle_dir}: policy class {str(arch['policy_class'])[:40]} unknown")
    kwargs = dict(arch["constructor"])
    for key in SPACES:
        kwargs[key] = _space(kwargs[key])
    for key, (module, names) in ALLOWED_CLASSES.items():
        if key in kwargs:
            if kwargs[key] not in names:
                raise ConfigError(
                    f"policy:{bundle_dir}: {key}={str(kwargs[key])[:40]} not in {sorted(names)}"
                )
            kwargs[key] = getattr(importlib.import_module(module), kwargs[key])
    policy = classes[arch["policy_class"]](lr_schedule=lambda _: 0.0, **kwargs)
    policy.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in bundle.weights.items()})
    policy.set_training_mode(False)
    return policy
