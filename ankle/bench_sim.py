"""`ankle bench ...`: speed measurements printed as tables (long ones stay out of the tests)."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from agents.controllers import FeedforwardController
from agents.numpy_policy import microseconds_per_call
from agents.project_config import ProjectConfig
from agents.rollout import run_strides
from envs.simulator import AnkleBatch

if TYPE_CHECKING:
    from sensing.pipeline import SensingPipeline


def _best_of(fn: Callable[[], object], repeats: int) -> float:
    """Seconds of the fastest of `repeats` single calls (the least disturbed by other load)."""
    return microseconds_per_call(fn, repeat=repeats, number=1) * 1e-6


def bench_dynamics(cfg: ProjectConfig, repeats: int = 5) -> str:
    """Integrator sub-steps per second (one ankle and a batch) and the cost of one stride."""
    lines = []
    for n in (1, 256):
        batch = AnkleBatch(cfg, n_envs=n)
        batch.reset(seeds=list(range(n)))
        command = np.zeros(n)
        steps = 2000 if n == 1 else 200
        batch.step(command)  # compile outside the timing

        def run(batch: AnkleBatch = batch, steps: int = steps, command: np.ndarray = command) -> None:
            for _ in range(steps):
                batch.step(command)

        seconds = _best_of(run, repeats)
        rate = steps * n * batch.n_sub / seconds
        lines.append(
            f"batch of {n:4d}: {rate:12,.0f} integrator steps/s  "
            f"({steps * n / seconds:10,.0f} control steps/s)"
        )
    batch = AnkleBatch(cfg, n_envs=1)
    controller = FeedforwardController(batch.damper, cfg.controllers.feedforward)

    def one_stride() -> None:
        batch.reset(seeds=[0])
        run_strides(batch, controller, 1)

    one_stride()
    stride_s = _best_of(one_stride, repeats)
    lines.append(f"one stride of the paper's simulation (feedforward, recorded): {stride_s * 1e3:.2f} ms")
    return "\n".join(lines)


def _per_call_us(fn: Callable[[np.ndarray], object], arg: np.ndarray, n: int) -> float:
    fn(arg)  # warm up outside the timing
    return microseconds_per_call(lambda: fn(arg), repeat=1, number=n)


def _stream_us_per_frame(pipeline: SensingPipeline, frames: np.ndarray) -> float:
    """Microseconds per frame of a sensing pipeline fed a stream frame by frame (best of 3)."""

    def stream(fr: np.ndarray) -> None:
        for frame in fr:
            pipeline.process(frame)

    return min(_per_call_us(stream, frames, 1) for _ in range(3)) / len(frames)


def bench_sensing(repeats: int = 2000) -> str:
    """Single-frame latency and batch throughput of the numpy force evaluator against torch
    eager inference of the same network, measured side by side."""
    import torch

    from sensing.datasets import Dataset
    from sensing.force_model import train_force_model
    from sensing.sensing_config import ForceModelRecipe

    rng = np.random.default_rng(0)
    x = rng.normal(0.0, 1.0, (2000, 15)) * 100.0 + 5000.0
    ds = Dataset(np.arange(2000) * 0.01, x[:, 2] - 5000.0, x)
    model, _, net = train_force_model(ds, ForceModelRecipe(epochs=1))
    net.eval()
    frame = x[0]
    mean32 = torch.from_numpy(model.mean.astype(np.float32))
    scale32 = torch.from_numpy(model.scale.astype(np.float32))

    def torch_eval(batch: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            t = (torch.from_numpy(batch.astype(np.float32)) - mean32) / scale32
            return net(t).numpy()

    single_np = min(_per_call_us(model, frame, repeats) for _ in range(3))
    single_torch = min(_per_call_us(torch_eval, frame[None], repeats) for _ in range(3))
    from sensing.pipeline import SensingPipeline
    from sensing.sensing_config import StanceConfig

    frames = np.hstack([x, x[::-1]])  # both modules: 30 channels a frame
    per_frame = _stream_us_per_frame(SensingPipeline(model, model, StanceConfig()), frames)
    window_pipeline = _cross_session_pipeline(frames[0])  # the named recipe's shape and window
    per_frame_window = _stream_us_per_frame(window_pipeline, frames)
    big = np.repeat(x, 50, axis=0)  # 100k frames
    batch_np = min(_per_call_us(model, big, 3) for _ in range(3))
    batch_torch = min(_per_call_us(torch_eval, big, 3) for _ in range(3))
    return "\n".join(
        [
            f"single frame: numpy {single_np:7.1f} us   torch eager {single_torch:7.1f} us   "
            f"(numpy {single_torch / single_np:.1f}x faster)",
            f"batch of {len(big):,}: numpy {len(big) / batch_np * 1e6:12,.0f} frames/s   "
            f"torch {len(big) / batch_torch * 1e6:12,.0f} frames/s",
            f"agreement: max |numpy - torch| = {np.max(np.abs(model(x) - torch_eval(x)[:, 0])):.2e}",
            f"sensing pipeline per frame (30 channels: health, both force models, stance, re-zeroing): "
            f"{per_frame:.1f} us",
            f"  with the cross-session recipe's models (a window of {window_pipeline.history + 1} frames, "
            f"{'-'.join(str(w.shape[1]) for w in window_pipeline.models[0].weights[:-1])}): "
            f"{per_frame_window:.1f} us",
        ]
    )


def _cross_session_pipeline(rest_uT: np.ndarray) -> SensingPipeline:
    """A pipeline whose two models have the shape of the named cross-session recipe (seeded
    random weights: the cost does not depend on them), tared at `rest_uT` (30,)."""
    from sensing.force_model import FORMAT_VERSION, NumpyMLP
    from sensing.magnetometer import CHANNEL_NAMES
    from sensing.pipeline import SensingPipeline
    from sensing.sensing_config import NAMED_RECIPES, StanceConfig

    recipe = NAMED_RECIPES["cross-session"]
    rng = np.random.default_rng(1)
    sizes = [15 * (recipe.history + 1), *recipe.hidden, 1]
    meta = {
        "format_version": FORMAT_VERSION,
        "channels": CHANNEL_NAMES,
        "recipe": recipe.model_dump(mode="json"),
        "rest_field_uT": [0.0] * 15,
    }
    models = [
        NumpyMLP(
            [rng.normal(0.0, 0.1, (a, b)) for a, b in zip(sizes, sizes[1:])],
            [rng.normal(0.0, 0.1, b) for b in sizes[1:]],
            np.zeros(sizes[0]),
            np.ones(sizes[0]),
            meta,
        )
        for _ in range(2)
    ]
    return SensingPipeline(models[0], models[1], StanceConfig(), reference_uT=rest_uT)


def _rates(steps: float, wall_s: float, cpu_s: float) -> tuple[float, float]:
    """Steps per wall-clock second and per CPU second of this process (every thread's: on a
    shared machine the CPU figure leaves out the time other jobs held the cores)."""
    return steps / wall_s, steps / max(cpu_s, 1e-9)


def _env_rate(env: Any, steps: int) -> tuple[float, float]:  # a gymnasium Env
    """Steps per second (wall, CPU) of a single environment under random actions (resets
    included)."""
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 1)).astype(np.float32)
    env.reset(seed=0)
    t0, c0 = time.perf_counter(), time.process_time()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return _rates(steps, time.perf_counter() - t0, time.process_time() - c0)


def _vector_rate(venv: Any, steps: int) -> tuple[float, float]:  # an AnkleVectorEnv
    """Steps per second (wall, CPU) summed over a batched environment's ankles under random
    actions."""
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, venv.num_envs, 1)).astype(np.float32)
    venv.reset(seed=0)
    t0, c0 = time.perf_counter(), time.process_time()
    for a in actions:
        venv.step(a)
    return _rates(steps * venv.num_envs, time.perf_counter() - t0, time.process_time() - c0)


def bench_env(repeats: int = 3, single_steps: int = 20_000, batch_steps: int = 300) -> str:
    """Steps per second of Pendulum-v1, our single environment (both through gymnasium.make)
    and the batched environment at 256 and 1024, and both on level walking (the `randomised`
    set) against walks (the `walks` set, same subject ranges), interleaved in one run; best of
    `repeats`, by the wall clock and by this process's CPU time."""
    import gymnasium as gym

    import envs  # noqa: F401 - registers the environments
    from envs.vector_env import AnkleVectorEnv

    subjects = {
        "Pendulum-v1 (gymnasium.make)": (gym.make("Pendulum-v1"), _env_rate, single_steps),
        "SemiActiveAnkle-v0 (gymnasium.make)": (gym.make("SemiActiveAnkle-v0"), _env_rate, single_steps),
        "single, level (randomised)": (gym.make("SemiActiveAnkle-v0", scenario="randomised"), _env_rate,
                                       single_steps),
        "single, walks": (gym.make("SemiActiveAnkle-v0", scenario="walks"), _env_rate, single_steps),
        "AnkleVectorEnv, 256 envs": (AnkleVectorEnv(256), _vector_rate, batch_steps),
        "256 envs, level (randomised)": (
            AnkleVectorEnv(256, scenario="randomised"), _vector_rate, batch_steps
        ),
        "256 envs, walks": (AnkleVectorEnv(256, scenario="walks"), _vector_rate, batch_steps),
        "AnkleVectorEnv, 1024 envs": (AnkleVectorEnv(1024), _vector_rate, batch_steps),
    }
    for env, rate, _ in subjects.values():
        rate(env, 200 if rate is _env_rate else 5)  # compile and warm up outside the timing
    best = {name: np.zeros(2) for name in subjects}
    for _ in range(repeats):
        for name, (env, rate, steps) in subjects.items():
            best[name] = np.maximum(best[name], rate(env, steps))
    pendulum = best["Pendulum-v1 (gymnasium.make)"]
    header = f"{'environment':40s} {'steps/s':>12s} {'vs Pendulum-v1':>15s} {'steps/CPU-s':>12s}"
    lines = [f"{header} {'(CPU)':>7s}"]
    for name, (wall, cpu) in best.items():
        ratio = best[name] / pendulum
        lines.append(f"{name:40s} {wall:12,.0f} {ratio[0]:14.1f}x {cpu:12,.0f} {ratio[1]:6.1f}x")
    for kind in ("single", "256 envs"):
        cost = best[f"{kind}, level (randomised)"] / best[f"{kind}, walks"]
        lines.append(f"{kind}: a walk's step costs {cost[0]:.2f}x a level step (CPU time {cost[1]:.2f}x; "
                     "target <= 1.10x)")
    lines.append(f"targets: single >= 1.4x, batched at 256 >= 25x (best of {repeats} interleaved runs; "
                 f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)")
    return "\n".join(lines)


def bench_train(total_steps: int = 65_536, n_envs: int = 64) -> str:
    """PPO's training throughput on the batched environment and on SB3's DummyVecEnv over
    single environments, in the same run and with the same hyperparameters, and the share of
    the time spent inside the environment."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper
    from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

    from agents.sb3_vec_env import SB3VecEnv
    from envs.ankle_env import SemiActiveAnkleEnv
    from envs.vector_env import AnkleVectorEnv

    class Timed(VecEnvWrapper):
        """Seconds spent in the wrapped environment's reset and step."""

        def __init__(self, venv: VecEnv) -> None:
            super().__init__(venv)
            self.seconds = 0.0

        def reset(self) -> VecEnvObs:
            t0 = time.perf_counter()
            obs = self.venv.reset()
            self.seconds += time.perf_counter() - t0
            return obs

        def step_wait(self) -> VecEnvStepReturn:
            t0 = time.perf_counter()
            out = self.venv.step_wait()
            self.seconds += time.perf_counter() - t0
            return out

    torch.set_num_threads(2)
    makers = {
        "batched (AnkleVectorEnv + SB3VecEnv)": lambda: SB3VecEnv(AnkleVectorEnv(n_envs)),
        "DummyVecEnv over SemiActiveAnkleEnv": lambda: DummyVecEnv([SemiActiveAnkleEnv] * n_envs),
    }
    lines = [f"PPO, {n_envs} environments, {total_steps:,} steps each, n_steps 256, batch 2048, 5 epochs:"]
    for name, make in makers.items():
        venv = Timed(make())
        model = PPO("MlpPolicy", venv, n_steps=256, batch_size=2048, n_epochs=5, seed=0, device="cpu")
        model.learn(256 * n_envs)  # warm-up: compiled kernels load, thread pools start
        venv.seconds = 0.0
        t0 = time.perf_counter()
        model.learn(total_steps, reset_num_timesteps=False)
        seconds = time.perf_counter() - t0
        lines.append(f"  {name:38s} {total_steps / seconds:9,.0f} steps/s   "
                     f"environment {100 * venv.seconds / seconds:4.1f} % of the time")
    return "\n".join(lines)
