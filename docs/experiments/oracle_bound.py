"""Does the oracle stay a bound? Its RMSE 10-55 % on the seeds where the headline's policies beat
it (randomised 1006 and 1015, held-out 900006 and 900017; `make headline`'s comparison warned
by up to 0.073 and 0.173 deg), with the headline's oracle budget (100 generations, no polish)
and one setting changed at a time. docs/compare.md quotes the output.

    python docs/experiments/oracle_bound.py [SET:SEED ...] [-- KEY=VALUE ...]

e.g. `python docs/experiments/oracle_bound.py randomised:1006 -- controllers.oracle.restarts=4`.
Without seeds, the four above; without settings, the greedy plan (lookahead_passes 0) and the
default (one lookahead pass). One line of JSON per run: the seed's mean, each stride's RMSE,
the largest restart spread and the seconds it took.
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


if __name__ == "__main__":
    args = sys.argv[1:]
    cut = args.index("--") if "--" in args else len(args)
    seeds, settings = args[:cut] or BEATEN, args[cut + 1 :]
    for where in seeds:
        for variant in [settings] if settings else VARIANTS:
            print(json.dumps(measure(where, variant)), flush=True)
