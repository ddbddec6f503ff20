"""A walk's cost per step against level walking's, in one process, interleaved: the batched
environment (256) and the single one on the `randomised` set (level walking, the same subject
ranges) and on `walks`, best of five runs each (docs/walks.md, "Cost per step").

    python docs/experiments/walk_step_cost.py
"""

from __future__ import annotations

import time

import numpy as np

from envs.ankle_env import SemiActiveAnkleEnv
from envs.vector_env import AnkleVectorEnv


def seconds(env: AnkleVectorEnv | SemiActiveAnkleEnv, steps: int) -> float:
    batched = isinstance(env, AnkleVectorEnv)
    action = np.zeros((env.num_envs, 1)) if batched else np.zeros(1)
    t0 = time.perf_counter()
    for _ in range(steps):
        out = env.step(action)
        if not batched and out[3]:
            env.reset()
    return time.perf_counter() - t0


def main() -> None:
    envs = {
        (kind, name): (AnkleVectorEnv(256, scenario=name) if kind == "256 envs"
                       else SemiActiveAnkleEnv(scenario=name))
        for kind in ("256 envs", "single") for name in ("randomised", "walks")
    }
    steps = {"256 envs": 300, "single": 6000}
    best = dict.fromkeys(envs, np.inf)
    for env in envs.values():
        env.reset(seed=0)
        seconds(env, 20)  # compile outside the timing
    for _ in range(5):
        for key, env in envs.items():
            best[key] = min(best[key], seconds(env, steps[key[0]]))
    for kind in steps:
        level, walk = best[(kind, "randomised")], best[(kind, "walks")]
        n = steps[kind] * (256 if kind == "256 envs" else 1)
        print(f"{kind}: level {n / level:,.0f} steps/s, walks {n / walk:,.0f} steps/s; "
              f"a walk's step costs {walk / level:.2f}x a level step")


if __name__ == "__main__":
    main()
