"""The deterministic actor of a Stable-Baselines3 policy, evaluated in numpy.

The prototype's host needs no torch, and one frame costs microseconds. The actor is a short
list of operations recorded in bundle.json (`actor_ops`) over weight arrays from weights.npz:
    ["linear", KEY]            x @ W.T + b with W = KEY.weight, b = KEY.bias
    ["tanh"], ["relu"], ["elu"], ["leaky_relu", slope], ["hardtanh", low, high], ["identity"]
then the action space's treatment, exactly as SB3's `predict(deterministic=True)`:
    PPO: the Gaussian's mean (action_net), clipped to the action space;
    SAC: tanh of the squashed Gaussian's mean (actor.mu), unscaled from [-1, 1] to the space;
    TD3: the actor's output (its last layer is a tanh), unscaled likewise.
Only these operations exist here, so a bundle can describe nothing that runs code.
"""

from __future__ import annotations

import timeit
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from configs.schema import ConfigError

if TYPE_CHECKING:
    import torch
    from stable_baselines3.common.policies import BasePolicy

_MODULE_OPS = {"Tanh": "tanh", "ReLU": "relu", "ELU": "elu", "Identity": "identity", "Flatten": "identity"}


def _module_ops(module: torch.nn.Module, prefix: str) -> list[list]:
    """The operations of a torch module (Linear, the supported activations, or a Sequential)."""
    name = type(module).__name__
    if name == "Sequential":
        return [op for i, child in enumerate(module) for op in _module_ops(child, f"{prefix}.{i}")]
    if name == "Linear":
        return [["linear", prefix]]
    if name in _MODULE_OPS:
        if name == "ELU" and float(module.alpha) != 1.0:
            raise ConfigError(
                f"policy layer {prefix}: ELU(alpha={float(module.alpha):g}) is not supported (alpha 1)"
            )
        return [[_MODULE_OPS[name]]]
    if name == "LeakyReLU":
        return [["leaky_relu", float(module.negative_slope)]]
    if name == "Hardtanh":
        return [["hardtanh", float(module.min_val), float(module.max_val)]]
    raise ConfigError(
        f"policy layer {prefix}: {name} has no numpy form; use Linear layers with "
        "Tanh, ReLU, ELU, LeakyReLU or Hardtanh activations"
    )


def actor_ops(policy: BasePolicy, algorithm: str) -> tuple[list[list], bool]:
    """The deterministic actor of an SB3 policy as operations, and whether its output is
    squashed to [-1, 1] (then unscaled onto the action space) rather than clipped."""
    features = policy.features_extractor if algorithm == "ppo" else policy.actor.features_extractor
    if type(features).__name__ != "FlattenExtractor":
        raise ConfigError(
            f"policy: features extractor {type(features).__name__}; bundles support FlattenExtractor"
        )
    if algorithm == "ppo":
        ops = _module_ops(policy.mlp_extractor.policy_net, "mlp_extractor.policy_net")
        ops += _module_ops(policy.action_net, "action_net")
        squash = bool(policy.squash_output)
        return (ops + [["tanh"]] if squash else ops), squash
    if algorithm == "sac":
        ops = _module_ops(policy.actor.latent_pi, "actor.latent_pi") + _module_ops(
            policy.actor.mu, "actor.mu"
        )
        return ops + [["tanh"]], True
    if algorithm == "td3":
        return _module_ops(policy.actor.mu, "actor.mu"), True
    raise ConfigError(f"policy: algorithm {algorithm!r} has no numpy actor (ppo, sac, td3)")


def _step(op: Sequence[Any], weights: dict[str, np.ndarray]) -> Callable[[np.ndarray], np.ndarray]:
    """One operation as a function, its arrays bound once (a frame then costs microseconds)."""
    kind = op[0]
    if kind == "linear":
        w_t = np.ascontiguousarray(weights[f"{op[1]}.weight"].T, dtype=np.float32)
        b = np.asarray(weights[f"{op[1]}.bias"], dtype=np.float32)
        return lambda x: x @ w_t + b
    if kind == "tanh":
        return np.tanh
    if kind == "relu":
        return lambda x: np.maximum(x, np.float32(0.0))
    if kind == "elu":
        return lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, np.float32(0.0))))
    if kind == "leaky_relu":
        slope = np.float32(op[1])
        return lambda x: np.where(x > 0, x, x * slope)
    if kind == "hardtanh":
        low, high = np.float32(op[1]), np.float32(op[2])
        return lambda x: np.clip(x, low, high)
    return lambda x: x  # identity


class NumpyActor:
    """Deterministic actions (n, action_dim) of normalised observations (n, obs_dim)."""

    def __init__(
        self,
        ops: list[list],
        weights: dict[str, np.ndarray],
        squash: bool,
        action_low: np.ndarray,
        action_high: np.ndarray,
    ) -> None:
        for op in ops:
            if op[0] not in {"linear", "identity", *_MODULE_OPS.values(), "leaky_relu", "hardtanh"}:
                raise ConfigError(f"bundle: actor operation {str(op[0])[:40]!r} is not one of this version's")
            if op[0] == "linear" and not {f"{op[1]}.weight", f"{op[1]}.bias"} <= weights.keys():
                raise ConfigError(f"bundle: weights.npz has no {str(op[1])[:80]}.weight/.bias")
        self.ops = [list(op) for op in ops]
        self.steps = [_step(op, weights) for op in ops]
        self.squash = squash
        self.low = np.asarray(action_low, dtype=np.float32).ravel()
        self.high = np.asarray(action_high, dtype=np.float32).ravel()
        bounds = f"bundle: action space low={self.low} high={self.high}"
        if self.low.shape != self.high.shape or not np.isfinite([*self.low, *self.high]).all():
            raise ConfigError(f"{bounds}: must be finite, one of each per action")
        if not (self.low < self.high).all():
            raise ConfigError(f"{bounds}: low must be below high")
        self.half_range = np.float32(0.5) * (self.high - self.low)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        for step in self.steps:
            x = step(x)
        if self.squash:  # SB3's unscale_action
            return self.low + (x + np.float32(1.0)) * self.half_range
        return np.clip(x, self.low, self.high)


def actor_of(policy: BasePolicy, algorithm: str) -> NumpyActor:
    """The numpy actor of an in-memory SB3 policy (what a bundle of it would load as)."""
    ops, squash = actor_ops(policy, algorithm)
    weights = {k: v.detach().cpu().numpy() for k, v in policy.state_dict().items()}
    return NumpyActor(ops, weights, squash, policy.action_space.low, policy.action_space.high)


def microseconds_per_call(fn: Callable[[], object], repeat: int = 7, number: int = 2000) -> float:
    """Best-of-`repeat` mean time of one call (timeit.repeat: least disturbed by other load)."""
    return 1e6 * min(timeit.repeat(fn, repeat=repeat, number=number)) / number
