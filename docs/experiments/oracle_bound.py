"""Does the oracle stay a bound? Its RMSE 10-55 % on the seeds where the headline's policies beat
it (randomised 1006 and 1015, held-out 900006 and 900017; `make headline`'s comparison warned
by up to 0.073 and 0.173 deg), with the headline's oracle budget (100 generations, no polish)
and one setting changed at a time. docs/compare.md quotes the output.

    python docs/experiments/oracle_bound.py [SET:SEED ...] [-- KEY=VALUE ...]

e.g. `python docs/experiments/oracle_bound.py randomised:1006 -- controllers.oracle.restarts=4`.
Without seeds, the four above; without settings, the greedy plan (lookahead_passes 0) and the
default (one lookahead pass). One line of JSON per run: the seed's mean, each stride's RMSE,
the largest restart spread and the seconds it took.

    python docs/experiments/oracle_bound.py --from-policy BUNDLE SET:SEED

drives the seed's first stride with a policy bundle's own commands (the headline's observation
terms), then plans the rest greedily from where it left the ankle: what the oracle could make
of the state that policy set up.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from agents.project_config import load_config
from agents.registry import make_controller
from agents.scenario_runs import load_scenario, run_scenario

HEADLINE_BUDGET = ["controllers.oracle.generations=100", "controllers.oracle.polish=false"]
BEATEN = ["randomised:1006", "randomised:1015", "held-out:900006", "held-out:900017"]
VARIANTS = [["controllers.oracle.lookahead_passes=0"], []]


def measure(where: str, overrides: list[str]) -> dict:
    name, _, seed = where.partition(":")
    cfg = load_config("configs/paper.yaml", HEADLINE_BUDGET + overrides)
    oracle = make_controller("oracle", cfg)
    start = time.perf_counter()
    (run,) = run_scenario(cfg, load_scenario(name), oracle, [int(seed)])
    strides = [m["rmse_10_55_deg"] for m in run.metrics]
    return {
        "seed": where, "settings": overrides, "rmse_deg": round(float(np.mean(strides)), 4),
        "strides_deg": [round(v, 3) for v in strides],
        "restart_spread_deg": round(max(v for s in oracle.report.restart_spread_deg for v in s), 4),
        "seconds": round(time.perf_counter() - start, 1),
    }


def from_policy(bundle: str, where: str) -> dict:
    """The policy's RMSE per stride, and the greedy oracle's on the later strides when the
    policy drives the first."""
    from agents.oracle import plan_strides
    from agents.scenario_runs import scenario_batch

    name, _, seed = where.partition(":")
    terms = ["env.observation.gait_phase=true", "env.observation.reference=true",
             "env.observation.history_length=4"]
    cfg = load_config("configs/paper.yaml", HEADLINE_BUDGET + terms)
    scenario = load_scenario(name)
    (run,) = run_scenario(cfg, scenario, make_controller(f"policy:{bundle}", cfg), [int(seed)])
    batch = scenario_batch(cfg, scenario, [int(seed)])
    for command in run.column("servo_cmd_deg")[run.stride == 0]:
        batch.step(np.array([command]))
    rest = scenario.strides - 1
    _, oracle_deg, _, _ = plan_strides(batch, rest, cfg.controllers.oracle, [[]] * rest, [])
    return {"seed": where, "policy_strides_deg": [round(m["rmse_10_55_deg"], 3) for m in run.metrics],
            "oracle_after_the_policys_first_stride_deg": [round(v, 3) for v in oracle_deg]}


if __name__ == "__main__":
    args = sys.argv[1:]
    if args[:1] == ["--from-policy"]:
        print(json.dumps(from_policy(args[1], args[2])))
        sys.exit(0)
    cut = args.index("--") if "--" in args else len(args)
    seeds, settings = args[:cut] or BEATEN, args[cut + 1 :]
    for where in seeds:
        for variant in [settings] if settings else VARIANTS:
            print(json.dumps(measure(where, variant)), flush=True)
