"""Does a recurrent policy help? sb3-contrib's RecurrentPPO beside SB3's PPO, both started
from the schedule (residual action 0, no cloning), on the headline's environment, for the same
wall-clock budget, then both judged on `validation` and `validation-nominal`.

    python docs/experiments/recurrent_ppo.py lstm 600 runs/exp/recurrent   # 600 s of training
    python docs/experiments/recurrent_ppo.py mlp 600 runs/exp/mlp
    python docs/experiments/recurrent_ppo.py mlp n671808 runs/exp/mlp-steps  # a step budget

The LSTM sees one observation at a time (`history_length: 1`: its memory replaces the
stack); the MLP sees the headline's last 4. Both: the headline's PPO settings (learning rate
3e-4). Prints and writes result.json (steps, wall time, RMSE 10-55 % on both sets). Not an
`ankle train` algorithm: a bundle has no numpy form of an LSTM (docs/headline_summary.md, ninth
round, says why it was not made one). Needs sb3-contrib (installed with the `[zoo]` extra).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecNormalize

from agents.bundle import normalisation_of
from agents.callbacks import evaluate
from agents.policy import PolicyController
from agents.project_config import ProjectConfig
from agents.registry import make_controller
from agents.train_config import load_train_config
from agents.training import make_training_env, project_config

HEADLINE = Path(__file__).resolve().parents[2] / "configs" / "train" / "headline.yaml"


class WallClockBudget(BaseCallback):
    """Stops training once `budget_s` of wall time has passed."""

    def __init__(self, budget_s: float) -> None:
        super().__init__()
        self.budget_s = budget_s

    def _on_training_start(self) -> None:
        self.started_s = time.perf_counter()

    def _on_step(self) -> bool:
        return time.perf_counter() - self.started_s < self.budget_s


class RecurrentController(PolicyController):
    """PolicyController's observation and action mapping around a RecurrentPPO model (its LSTM
    state carried from step to step, reset with the episodes)."""

    def __init__(self, model: BaseAlgorithm, venv: VecNormalize, cfg: ProjectConfig) -> None:
        info = {
            "observation": {"config": cfg.env.observation.model_dump()},
            "action": {"config": cfg.env.action.model_dump()},
        }
        super().__init__(None, info, normalisation_of(venv), cfg, "recurrent-ppo")  # type: ignore[arg-type]
        self.model = model

    def reset(self, n_envs: int) -> None:
        super().reset(n_envs)
        self.lstm_state = None
        self.episode_start = np.ones(n_envs, dtype=bool)

    def act_on_observation(self, obs: np.ndarray) -> np.ndarray:
        action, self.lstm_state = self.model.predict(
            self.normalise(obs), state=self.lstm_state, episode_start=self.episode_start, deterministic=True
        )
        self.episode_start = np.zeros_like(self.episode_start)
        return np.clip(action, -1.0, 1.0)


def main(kind: str, budget: str, out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    max_steps = int(budget[1:]) if budget.startswith("n") else 10**9
    budget_s = float("inf") if budget.startswith("n") else float(budget)
    tcfg = load_train_config(HEADLINE)
    overrides = list(tcfg.overrides)
    if kind == "lstm":
        overrides = [o for o in overrides if "history_length" not in o] + ["env.observation.history_length=1"]
    tcfg = tcfg.model_copy(update={"overrides": overrides, "pretrain": None})
    cfg = project_config(tcfg)
    # the headline's PPO settings (learning rate 3e-4 since the ninth round), read from its YAML
    run = {"seed": 0, "device": "cpu", "verbose": 0, "tensorboard_log": str(out / "tb")}
    ppo = {**tcfg.hyperparameters, **run}
    venv = VecNormalize(make_training_env(cfg, tcfg), norm_obs=True, norm_reward=True, gamma=ppo["gamma"])
    if kind == "lstm":
        from sb3_contrib import RecurrentPPO

        lstm = dict(net_arch=[64], lstm_hidden_size=64, log_std_init=-2.0, enable_critic_lstm=True)
        model: BaseAlgorithm = RecurrentPPO("MlpLstmPolicy", venv, policy_kwargs=lstm, **ppo)
    else:
        model = PPO("MlpPolicy", venv, policy_kwargs=dict(net_arch=[64, 64], log_std_init=-2.0), **ppo)
    started_s = time.perf_counter()
    model.learn(total_timesteps=max_steps, callback=WallClockBudget(budget_s))
    wall_s = time.perf_counter() - started_s
    if kind == "lstm":
        controller: PolicyController = RecurrentController(model, venv, cfg)
    else:
        controller = PolicyController.from_model(model, venv, cfg, "ppo")
    result: dict = {"kind": kind, "steps": model.num_timesteps, "wall_s": wall_s}
    result["steps_per_s"] = model.num_timesteps / wall_s
    baseline = make_controller("feedforward:sensed", cfg)
    for name in ("validation", "validation-nominal"):
        every_seed = tcfg.eval.model_copy(update={"scenario": name, "seeds": 20})
        on_set = tcfg.model_copy(update={"eval": every_seed})
        result[name] = evaluate(cfg, on_set, controller).metrics["rmse_10_55_deg"]
        result[f"{name} feedforward:sensed"] = evaluate(cfg, on_set, baseline).metrics["rmse_10_55_deg"]
    (out / "result.json").write_text(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], sys.argv[2], Path(sys.argv[3]))))
