"""The force estimator: an MLP from 15 field channels to one force, trained as in the paper.

Default recipe (paper II-C): inputs standardised with the training set's mean and SD,
15 -> 64 -> 32 -> 1 with ReLU, Adam at 1e-3, MSE loss, 200 epochs, random 70/15/15 split,
seeded. Options (never silent): other widths, a tare (`recipe.tare`): inputs relative to
each session's unloaded reference field (sensing/tare.py), which removes the offset that moves
between sessions and lets the pipeline re-zero in swing, and a history window
(`recipe.history` = k): the inputs are the frames t, t-1, ..., t-k of the stream, blocks of 15
nearest first (`window_inputs`), so labels that lag the field are learnt without knowing the
lag at test time.

A saved model directory holds `weights.npz` (layers, standardisation over all (k + 1) 15
inputs) and `metadata.json` (format version, channel layout, recipe with its history,
metrics, and `rest_field_uT`: the training sessions' mean unloaded field, against which the
pipeline checks a tare and maps a live reference).
`NumpyMLP` evaluates it without torch for the real-time path; torch is needed only to train.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from configs.schema import ConfigError
from configs.untrusted import MiB, read_json_file, read_npz
from sensing.datasets import Dataset
from sensing.magnetometer import CHANNEL_NAMES
from sensing.sensing_config import ForceModelRecipe
from sensing.tare import TareError, session_references

FORMAT_VERSION = 3  # 3: the recipe may carry a history window (older readers refuse it)
READABLE_VERSIONS = (1, 2, 3)  # version 1 has no unloaded_uT: no re-zeroing for those models


MAX_FORCE_MODEL_BYTES = 16 * MiB  # a force MLP is tens of kB


class ModelFormatError(ValueError):
    """A model directory is missing, from another format version or another channel layout."""


def window_inputs(frames_uT: np.ndarray, previous_uT: np.ndarray, history: int) -> np.ndarray:
    """(T, (history + 1) C) network inputs from frames (T, C) and the frames before each
    (T, >= history, C), nearest first: [x(t), x(t-1), ..., x(t-history)]. The one home of the
    window's layout (training, `predict` and the pipeline's batch path)."""
    frames = np.asarray(frames_uT, dtype=float)
    if history == 0:
        return frames
    stack = np.concatenate([frames[:, None, :], np.asarray(previous_uT)[:, :history, :]], axis=1)
    return stack.reshape(frames.shape[0], -1)


def model_inputs(ds: Dataset, tare: bool, unloaded_max: float, history: int = 0) -> np.ndarray:
    """Channels as the network sees them before standardisation: the history window, relative
    to each session's unloaded reference when tared."""
    if not tare:
        return window_inputs(ds.channels_uT, ds.previous_uT, history)
    ref = session_references(ds.channels_uT, ds.force_N, ds.session, unloaded_max)
    return window_inputs(ds.channels_uT - ref, ds.previous_uT - ref[:, None, :], history)


def rest_field(ds: Dataset, unloaded_max: float) -> np.ndarray | None:
    """The training data's unloaded field: the mean over sessions of each session's reference
    (None when a session has no unloaded sample). The pipeline checks a tare against it."""
    try:
        refs = session_references(ds.channels_uT, ds.force_N, ds.session, unloaded_max)
    except TareError:
        return None
    return np.mean([refs[ds.session == s][0] for s in np.unique(ds.session)], axis=0)


@dataclass
class NumpyMLP:
    """Torch-free evaluator of a saved force model: standardise, then dense ReLU layers."""

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    mean: np.ndarray
    scale: np.ndarray
    metadata: dict

    @classmethod
    def load(cls, model_dir: Path) -> NumpyMLP:
        model_dir = Path(model_dir)
        meta_path, weights_path = model_dir / "metadata.json", model_dir / "weights.npz"
        if not meta_path.is_file() or not weights_path.is_file():
            raise ModelFormatError(f"{model_dir}: not a force model (needs metadata.json and weights.npz)")
        try:
            meta = read_json_file(meta_path, str(meta_path))
        except ConfigError as exc:
            raise ModelFormatError(str(exc)) from None
        if not isinstance(meta, dict):
            raise ModelFormatError(f"{meta_path}: not a JSON object")
        if meta.get("format_version") not in READABLE_VERSIONS:
            raise ModelFormatError(
                f"{model_dir}: format_version {meta.get('format_version')!r}, "
                f"this version reads {', '.join(map(str, READABLE_VERSIONS))}"
            )
        if meta.get("channels") != CHANNEL_NAMES:
            raise ModelFormatError(
                f"{model_dir}: channel layout {meta.get('channels')} differs from {CHANNEL_NAMES}"
            )
        try:
            npz = read_npz(weights_path, str(weights_path), MAX_FORCE_MODEL_BYTES)  # runs no code
            n = int(npz["n_layers"])
            layers = [npz[f"w{k}"] for k in range(n)], [npz[f"b{k}"] for k in range(n)]
            model = cls(*layers, npz["mean"], npz["scale"], meta)
        except ConfigError as exc:
            raise ModelFormatError(str(exc)) from None
        except (ValueError, KeyError, TypeError) as exc:
            what = f"{type(exc).__name__}: {str(exc)[:100]}"
            raise ModelFormatError(f"{weights_path}: not the arrays of a force model ({what})") from None
        inputs = len(CHANNEL_NAMES) * (model.history + 1)
        if model.weights[0].shape[0] != inputs or model.mean.shape != (inputs,):
            raise ModelFormatError(
                f"{model_dir}: {model.weights[0].shape[0]} inputs, but a history of {model.history} "
                f"frames needs {inputs}"
            )
        return model

    @property
    def history(self) -> int:
        """Previous frames the model reads beside the present one (0: one frame)."""
        return int(self.metadata["recipe"].get("history", 0))

    @property
    def tared(self) -> bool:
        """True if the model reads inputs relative to an unloaded reference."""
        return bool(self.metadata["recipe"].get("tare", False))

    @property
    def rest_field_uT(self) -> np.ndarray | None:
        """The training data's unloaded field (None for a version-1 model or data without one)."""
        value = self.metadata.get("rest_field_uT")
        return None if value is None else np.asarray(value, dtype=float)

    @property
    def unloaded_uT(self) -> np.ndarray | None:
        """The unloaded field in the model's input space: zero if tared, else the rest field."""
        rest = self.rest_field_uT
        return None if rest is None else (np.zeros_like(rest) if self.tared else rest)

    @property
    def force_unit(self) -> str:
        return str(self.metadata.get("force_unit", "N"))

    def __call__(self, channels_uT: np.ndarray) -> np.ndarray:
        """Force for (n,) or (T, n) inputs, n = 15 (history + 1) (`window_inputs`; relative to
        the reference if the model is tared)."""
        h = (np.asarray(channels_uT, dtype=np.float64) - self.mean) / self.scale
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ w + b
            if k < last:
                np.maximum(h, 0.0, out=h)
        return h[..., 0]


@dataclass
class TrainingReport:
    """The paper's figures of one training run (validation MSE/RMSE, test MAE), and its cost."""

    validation_mse: float
    validation_rmse: float
    test_mae: float
    seconds: float
    n_train: int


def _mlp(sizes: list[int]) -> Any:
    """Linear layers of these widths with a ReLU between each two (torch, seeded before)."""
    from torch import nn

    layers: list[nn.Module] = []
    for k in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[k], sizes[k + 1]))
        if k < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def _fit(net: Any, train: tuple, validation: tuple, recipe: ForceModelRecipe, y_scale: float,
         progress: bool) -> None:
    """Adam on minibatches in a seeded order for the recipe's epochs (MSE on the scaled force);
    with `progress`, the validation MSE in the data's unit ten times along the way."""
    import torch
    from torch import nn

    (x_tr, y_tr), (x_va, y_va) = train, validation
    opt = torch.optim.Adam(net.parameters(), lr=recipe.learning_rate)
    loss_fn = nn.MSELoss()
    gen = torch.Generator().manual_seed(recipe.seed)
    for epoch in range(recipe.epochs):
        net.train()
        perm = torch.randperm(len(x_tr), generator=gen)
        for start in range(0, len(x_tr), recipe.batch_size):
            batch = perm[start : start + recipe.batch_size]
            opt.zero_grad()
            loss = loss_fn(net(x_tr[batch]), y_tr[batch])
            loss.backward()
            opt.step()
        if progress and (epoch + 1) % max(1, recipe.epochs // 10) == 0:
            with torch.no_grad():
                val = float(loss_fn(net(x_va), y_va)) * y_scale**2
            print(f"  epoch {epoch + 1:4d}/{recipe.epochs}: validation MSE {val:.3f}", flush=True)


def train_force_model(
    ds: Dataset, recipe: ForceModelRecipe, progress: bool = False
) -> tuple[NumpyMLP, TrainingReport, object]:
    """Train the MLP; returns the numpy evaluator, the paper's figures and the torch module."""
    import torch
    from torch import nn

    rng = np.random.default_rng(recipe.seed)
    torch.manual_seed(recipe.seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a 15-64-32-1 net trains faster on one thread than on many
    x_all = model_inputs(ds, recipe.tare, recipe.unloaded_max, recipe.history)
    y_all = ds.force_N
    order = rng.permutation(len(ds))
    n_train = int(round(recipe.split[0] * len(ds)))
    n_val = int(round(recipe.split[1] * len(ds)))
    tr, va, te = order[:n_train], order[n_train : n_train + n_val], order[n_train + n_val :]
    mean = x_all[tr].mean(axis=0)
    scale = x_all[tr].std(axis=0)
    scale[scale < 1e-9] = 1.0
    net = _mlp([x_all.shape[1], *recipe.hidden, 1])

    # scale_output: the network learns force / (training peak |force|), O(1) like its inputs;
    # the scale is folded into the last layer afterwards, so the saved model reads as any other
    y_scale = float(np.max(np.abs(y_all[tr]))) if recipe.scale_output else 1.0
    y_scale = y_scale if y_scale > 0.0 else 1.0

    def tensor(idx: np.ndarray) -> tuple:
        x = torch.from_numpy(((x_all[idx] - mean) / scale).astype(np.float32))
        return x, torch.from_numpy((y_all[idx][:, None] / y_scale).astype(np.float32))

    t0 = time.perf_counter()
    _fit(net, tensor(tr), tensor(va), recipe, y_scale, progress)
    seconds = time.perf_counter() - t0
    with torch.no_grad():  # the output back in the data's unit, in the module and the export
        net[-1].weight.mul_(y_scale)
        net[-1].bias.mul_(y_scale)
    torch.set_num_threads(threads)
    linears = [m for m in net if isinstance(m, nn.Linear)]
    model = NumpyMLP(
        [m.weight.detach().numpy().T.astype(np.float64) for m in linears],
        [m.bias.detach().numpy().astype(np.float64) for m in linears],
        mean,
        scale,
        {},
    )
    val_err = model(x_all[va]) - y_all[va]
    test_err = model(x_all[te]) - y_all[te]
    rest = rest_field(ds, recipe.unloaded_max)
    report = TrainingReport(
        validation_mse=float(np.mean(val_err**2)),
        validation_rmse=float(np.sqrt(np.mean(val_err**2))),
        test_mae=float(np.mean(np.abs(test_err))),
        seconds=seconds,
        n_train=len(tr),
    )
    model.metadata = {
        "format_version": FORMAT_VERSION,
        "channels": CHANNEL_NAMES,
        "recipe": recipe.model_dump(mode="json"),
        "force_unit": ds.force_unit,
        "full_scale": float(np.max(np.abs(y_all))),
        "rest_field_uT": None if rest is None else rest.tolist(),
        "training": report.__dict__,
    }
    return model, report, net


def save_model(model: NumpyMLP, model_dir: Path) -> None:
    """Write metadata.json, then weights.npz, each replaced atomically (a killed save leaves the
    old file or the new one, never half of one). weights.npz comes last: caches take it as the
    sign of a complete model, so a reader racing a writer never finds weights without metadata."""
    model_dir = Path(model_dir)
    model_dir.mkdir(parents=True, exist_ok=True)
    arrays = {f"w{k}": w for k, w in enumerate(model.weights)}
    arrays.update({f"b{k}": b for k, b in enumerate(model.biases)})
    tmp = model_dir / f"metadata.json.{os.getpid()}.tmp"  # per writer: concurrent saves never share one
    with tmp.open("w") as f:
        f.write(json.dumps(model.metadata, indent=2))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, model_dir / "metadata.json")
    tmp = model_dir / f"weights.npz.{os.getpid()}.tmp"
    with tmp.open("wb") as f:
        np.savez(f, n_layers=len(model.weights), mean=model.mean, scale=model.scale, **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, model_dir / "weights.npz")


def predict(model: NumpyMLP, ds: Dataset) -> np.ndarray:
    """Estimates for a dataset, tared from its own unloaded samples if the model is tared."""
    unloaded_max = float(model.metadata["recipe"].get("unloaded_max", 0.0))
    return model(model_inputs(ds, model.tared, unloaded_max, model.history))


def error_figures(estimate: np.ndarray, reference: np.ndarray, full_scale: float) -> dict[str, float]:
    err = estimate - reference
    rmse = float(np.sqrt(np.mean(err**2)))
    return {
        "rmse": rmse,
        "mae": float(np.mean(np.abs(err))),
        "rmse_pct_full_scale": 100.0 * rmse / full_scale,
    }
