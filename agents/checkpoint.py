"""Training checkpoints with no pickle in them, so that `--resume` of a run directory runs no
code from it.

checkpoints/latest/ (written whole, agents/atomic_dir.py):
    params.pt           every network's and optimiser's state dict and the algorithm's extra
                        tensors (SAC's entropy coefficient), by `torch.save`; read back with
                        `torch.load(weights_only=True)`, which accepts tensors and plain
                        containers only
    vecnormalize.json   VecNormalize's running statistics and settings
    replay_buffer.npz   the off-policy replay buffer's arrays (SAC, TD3), read without pickle
    state.json          step and update counters, best evaluation so far and the step of the
                        next evaluation, the recent episodes' statistics, torch's, numpy's and
                        the action space's RNG
    best/               a copy of the run's best/ bundle as it stood, so that a resume can put
                        back the one that evaluations after the checkpoint may have replaced
    COMPLETE            written last: the directory is whole
The model itself is rebuilt from train.yaml (the same constructor as a fresh run), then these
are loaded into it. A checkpoint is written between two rollouts only (after an update), where
nothing but these is in flight, so that a resumed run continues as the uninterrupted one does
(docs/training.md).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
import zipfile
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from agents.atomic_dir import MARKER, complete_dir, marker_step, settle, write_dir
from configs.schema import ConfigError, positive_number, short_repr
from configs.untrusted import MiB, open_regular, read_json_file, read_npz

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.running_mean_std import RunningMeanStd
    from stable_baselines3.common.vec_env import VecNormalize

MAX_PARAMS_BYTES = 1024 * MiB  # networks and optimiser states of an MLP policy: megabytes
REPLAY_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def latest_dir(run_dir: Path) -> Path:
    return Path(run_dir) / "checkpoints" / "latest"


def find_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint of a run (also after a kill mid-swap), or None."""
    return complete_dir(latest_dir(run_dir))


def vecnormalize_state(vecnorm: VecNormalize) -> dict:
    def rms(r: RunningMeanStd) -> dict:
        return {
            "mean": np.asarray(r.mean).tolist(),
            "var": np.asarray(r.var).tolist(),
            "count": float(r.count),
        }

    return {
        "obs_rms": rms(vecnorm.obs_rms),
        "ret_rms": rms(vecnorm.ret_rms),
        "returns": vecnorm.returns.tolist(),
        "clip_obs": vecnorm.clip_obs,
        "clip_reward": vecnorm.clip_reward,
        "gamma": vecnorm.gamma,
        "epsilon": vecnorm.epsilon,
        "norm_obs": vecnorm.norm_obs,
        "norm_reward": vecnorm.norm_reward,
    }


def _statistics(state: dict, key: str, shape: tuple, where: str) -> tuple[np.ndarray, np.ndarray, float]:
    """One running mean/variance/count of vecnormalize.json: the env's shape, finite, variances
    >= 0 and a count > 0 (a NaN variance would turn every observation into NaN)."""
    mean = np.asarray(state[key]["mean"], dtype=np.float64)
    var = np.asarray(state[key]["var"], dtype=np.float64)
    count = float(state[key]["count"])
    if mean.shape != shape or var.shape != shape:
        raise ConfigError(f"{where}: {key} has shape {mean.shape}/{var.shape}, the env {shape}")
    if not (np.isfinite(mean).all() and np.isfinite(var).all()) or (var < 0).any():
        raise ConfigError(f"{where}: {key}.mean/var must be finite, variances >= 0 (NaN or inf found)")
    if not (math.isfinite(count) and count > 0):
        raise ConfigError(f"{where}: {key}.count={count:g}: must be a finite number > 0")
    return mean, var, count


VECNORMALIZE_SETTINGS = ("clip_obs", "clip_reward", "gamma", "epsilon", "norm_obs", "norm_reward")


def restore_vecnormalize(vecnorm: VecNormalize, state: dict, where: str = "vecnormalize.json") -> None:
    """VecNormalize's statistics and settings from vecnormalize.json, each checked first."""
    restored = {
        key: _statistics(state, key, np.shape(getattr(vecnorm, key).mean), where)
        for key in ("obs_rms", "ret_rms")
    }
    settings = {key: state[key] for key in VECNORMALIZE_SETTINGS}
    for key in ("clip_obs", "clip_reward", "gamma", "epsilon"):
        if not positive_number(settings[key]):
            raise ConfigError(f"{where}: {key}={str(settings[key])[:40]}: must be a finite number > 0")
    for key in ("norm_obs", "norm_reward"):
        if not isinstance(settings[key], bool):
            raise ConfigError(f"{where}: {key}={str(settings[key])[:40]}: must be true or false")
    for key, (mean, var, count) in restored.items():
        target = getattr(vecnorm, key)
        target.mean, target.var, target.count = mean, var, count
    returns = np.asarray(state["returns"], dtype=np.float64)
    if returns.shape == vecnorm.returns.shape and np.isfinite(returns).all():
        vecnorm.returns = returns
    for key, value in settings.items():
        setattr(vecnorm, key, value)


def _rng_state(model: BaseAlgorithm | None = None) -> dict:
    """torch's and numpy's global generators, and the action space's (SAC's and TD3's random
    actions before `learning_starts` are drawn from it)."""
    import torch

    bitgen, keys, pos, has_gauss, cached = np.random.get_state()
    state = {
        "torch": torch.get_rng_state().tolist(),
        "numpy": [bitgen, keys.tolist(), int(pos), int(has_gauss), float(cached)],
    }
    if model is not None:
        state["action_space"] = model.action_space.np_random.bit_generator.state
    return state


def _restore_rng(state: dict, model: BaseAlgorithm | None = None) -> None:
    import torch

    torch.set_rng_state(torch.tensor(state["torch"], dtype=torch.uint8))
    bitgen, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((bitgen, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
    if model is not None and "action_space" in state:
        model.action_space.np_random.bit_generator.state = state["action_space"]


@contextmanager
def rng_untouched() -> Iterator[None]:
    """Whatever runs within leaves the global generators as it found them: an evaluation then
    changes nothing in training, whether it runs, runs again after a resume, or not at all."""
    state = _rng_state()
    try:
        yield
    finally:
        _restore_rng(state)


def save_checkpoint(model: BaseAlgorithm, run_dir: Path, progress: dict[str, Any]) -> Path:
    """Write checkpoints/latest/ whole (a kill at any point leaves a complete checkpoint);
    `progress` (the best evaluation so far, the next evaluation's step) goes into state.json."""
    import torch

    names, variables = model._get_torch_save_params()
    payload = {
        "state_dicts": model.get_parameters(),
        "variables": {name: _getattr_path(model, name).detach().clone() for name in variables},
    }
    with write_dir(latest_dir(run_dir), model.num_timesteps) as tmp:
        torch.save(payload, tmp / "params.pt")
        vecnorm = model.get_vec_normalize_env()
        if vecnorm is not None:
            (tmp / "vecnormalize.json").write_text(json.dumps(vecnormalize_state(vecnorm)))
        buffer = getattr(model, "replay_buffer", None)
        if buffer is not None:
            arrays = {f: getattr(buffer, f) for f in REPLAY_FIELDS if getattr(buffer, f, None) is not None}
            np.savez(tmp / "replay_buffer.npz", pos=buffer.pos, full=buffer.full, **arrays)
        best = complete_dir(Path(run_dir) / "best")
        if best is not None:
            copy_plain_tree(best, tmp / "best")
        episodes = [{k: float(v) for k, v in info.items()} for info in model.ep_info_buffer or ()]
        state = {
            "num_timesteps": model.num_timesteps,
            "n_updates": getattr(model, "_n_updates", 0),
            "episode_num": getattr(model, "_episode_num", 0),
            **progress,
            "episode_infos": episodes,
            "rng": _rng_state(model),
            "saved_at": time.time(),
        }
        (tmp / "state.json").write_text(json.dumps(state))
    return latest_dir(run_dir)


def copy_plain_tree(source: Path, target: Path, skip: tuple[str, ...] = ()) -> None:
    """Copy directories and regular files; a symlink, FIFO or device (planted in a run
    directory: it could point anywhere, or never end) is refused in one line."""
    target.mkdir(parents=True, exist_ok=True)
    for entry in os.scandir(source):
        if entry.name in skip:
            continue
        if entry.is_dir(follow_symlinks=False):
            copy_plain_tree(Path(entry.path), target / entry.name)
        elif entry.is_file(follow_symlinks=False):
            shutil.copy2(entry.path, target / entry.name)
        else:
            raise ConfigError(f"{entry.path}: not a regular file or directory (a link, FIFO, device)")


def restore_best(run_dir: Path, ckpt: Path) -> None:
    """Put back best/ as the checkpoint saw it: a bundle kept by an evaluation after the
    checkpoint belongs to the discarded steps (and that evaluation is redone)."""
    kept, best = ckpt / "best", Path(run_dir) / "best"
    current = complete_dir(best)
    if kept.is_dir() and marker_step(kept) is not None:
        if current is not None and marker_step(current) == marker_step(kept):
            return
        with write_dir(best, marker_step(kept) or 0) as tmp:
            copy_plain_tree(kept, tmp, skip=(MARKER,))
    elif current is not None:
        settle(best)
        shutil.rmtree(best)


def _getattr_path(obj: object, dotted: str) -> Any:
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


MAX_STEPS = 10**12  # a million times the longest run here; 10^40 is a damaged file


def read_state(ckpt: Path) -> dict:
    """state.json, its counters whole numbers in [0, MAX_STEPS] and its best score a number
    >= 0 (inf before the first evaluation), never NaN."""
    path = ckpt / "state.json"
    state = read_json_file(path, f"checkpoint {path}")
    if not isinstance(state, dict):
        raise ConfigError(f"checkpoint {ckpt}/state.json: not a JSON object")
    for key in ("num_timesteps", "n_updates", "episode_num"):
        value = state.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_STEPS:
            raise ConfigError(
                f"checkpoint {path}: {key}={short_repr(value)}: allowed a whole number "
                f"0 <= {key} <= {MAX_STEPS:g}"
            )
    best = state.get("best_rmse_10_55_deg")
    if isinstance(best, bool) or not isinstance(best, int | float) or math.isnan(best) or best < 0:
        raise ConfigError(
            f"checkpoint {path}: best_rmse_10_55_deg={short_repr(best)}: allowed a number >= 0 "
            "(Infinity before the first evaluation), not NaN"
        )
    return state


# a field missing, of another type or shape: a damaged file, refused in one line naming it
MALFORMED = (KeyError, TypeError, ValueError, IndexError, AttributeError)


def _what(exc: Exception) -> str:
    return f"{type(exc).__name__}: {str(exc)[:80]}"


def _restore_replay_buffer(buffer: Any, ckpt: Path) -> None:
    """The off-policy replay buffer's arrays, each shape checked against the model's; the file
    may hold no more than the model's buffer (read bounded by its size)."""
    targets = {f: getattr(buffer, f) for f in REPLAY_FIELDS if getattr(buffer, f, None) is not None}
    budget = sum(t.nbytes for t in targets.values()) + 64 * 1024  # beside pos and full
    npz = read_npz(ckpt / "replay_buffer.npz", f"checkpoint {ckpt}/replay_buffer.npz", budget)
    for field, target in targets.items():
        if field in npz:
            if target.shape != npz[field].shape:
                raise ConfigError(
                    f"checkpoint {ckpt}: replay buffer {field} {npz[field].shape}, the model {target.shape}"
                )
            target[...] = npz[field]
    buffer.pos, buffer.full = int(npz["pos"]), bool(npz["full"])


def load_checkpoint(model: BaseAlgorithm, ckpt: Path) -> dict:
    """Load a checkpoint into a freshly built model of the same configuration; returns
    state.json. Refuses (ConfigError) anything torch's weights-only reader does not accept."""
    import torch

    state = read_state(ckpt)  # checked before anything is loaded into the model
    try:
        with open_regular(ckpt / "params.pt", f"checkpoint {ckpt}/params.pt", MAX_PARAMS_BYTES) as f:
            payload = torch.load(f, map_location="cpu", weights_only=True)
    except ConfigError:
        raise
    except Exception as exc:  # noqa: BLE001 - whatever torch's weights-only reader cannot read is refused
        first = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise ConfigError(f"checkpoint {ckpt}/params.pt: refused (not plain tensors): {first}") from None
    try:
        model.set_parameters(payload["state_dicts"], exact_match=True)
        for name, value in payload["variables"].items():
            _getattr_path(model, name).data.copy_(value)
    except (KeyError, ValueError, RuntimeError) as exc:
        raise ConfigError(
            f"checkpoint {ckpt}: does not fit this training configuration: {str(exc)[:200]}"
        ) from None
    vecnorm = model.get_vec_normalize_env()
    stats = ckpt / "vecnormalize.json"
    if vecnorm is not None and stats.is_file():
        try:
            restore_vecnormalize(vecnorm, read_json_file(stats, f"checkpoint {stats}"), f"checkpoint {stats}")
        except ConfigError:
            raise
        except MALFORMED as exc:
            raise ConfigError(f"checkpoint {ckpt}/vecnormalize.json: malformed ({_what(exc)})") from None
    buffer = getattr(model, "replay_buffer", None)
    if buffer is not None and (ckpt / "replay_buffer.npz").is_file():
        try:
            _restore_replay_buffer(buffer, ckpt)
        except ConfigError:
            raise
        except (*MALFORMED, zipfile.BadZipFile, EOFError, OSError) as exc:
            raise ConfigError(f"checkpoint {ckpt}/replay_buffer.npz: malformed ({_what(exc)})") from None
    try:
        model.num_timesteps = int(state["num_timesteps"])
        model._n_updates = int(state["n_updates"])
        model._episode_num = int(state["episode_num"])
        state["best_rmse_10_55_deg"] = float(state["best_rmse_10_55_deg"])
        # a checkpoint of an earlier version does not say: evaluate at once
        state["next_evaluation_step"] = int(state.get("next_evaluation_step", model.num_timesteps))
        _restore_rng(state["rng"], model)
        infos = state.get("episode_infos", [])
        model.ep_info_buffer = deque(infos, maxlen=model._stats_window_size)
        model.ep_success_buffer = deque(maxlen=model._stats_window_size)
    except MALFORMED as exc:
        raise ConfigError(f"checkpoint {ckpt}/state.json: malformed ({_what(exc)})") from None
    return state


def prepare_resume(run_dir: Path) -> Path | None:
    """The checkpoint to resume from, moved into checkpoints/latest/ after a kill mid-swap;
    None when the run stopped before its first."""
    if complete_dir(latest_dir(run_dir)) is None and (latest_dir(run_dir) / "model.zip").is_file():
        raise ConfigError(
            f"--resume {run_dir}: a checkpoint of an earlier version (pickled model.zip), which "
            "this version does not unpickle; start a new run"
        )
    return settle(latest_dir(run_dir))
