"""The same trained policy with earned authority at other thresholds (docs/no-harm.md): copies
of a residual policy's bundle whose action config carries `authority`, for `ankle compare`.

    python docs/experiments/earned_authority.py runs/x/best runs/gated 3:4 3:4:0 2.5:3.5:0.5
    ankle compare --controllers policy:runs/x/best,policy:runs/gated/from3-full4-first1,... \
        --scenarios validation,validation-nominal

FROM:FULL[:FIRST] gives from_error_deg, full_error_deg and before_first_stride (default 1):
runs/gated/from3-full4-first1/ and the others hold the actor, normalisation and config as
trained; bundle.json's action.config gains the authority, and a low-pass filter moves from the
command to the correction (`filter_input: residual`; ActionConfig refuses authority with a
command filter, which would lag the schedule itself where the authority is 0).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from agents.atomic_dir import write_dir
from agents.bundle import load_bundle
from envs.env_config import ActionConfig


def gated_copy(bundle_dir: Path, out: Path, authority: dict[str, float]) -> Path:
    bundle = load_bundle(bundle_dir)
    action = dict(bundle.info["action"].get("config", {}))
    action["authority"] = authority
    action["filter_input"] = "residual"  # a command filter would lag the schedule itself
    ActionConfig(**action)  # refuses an absolute-action policy or disordered thresholds
    info = {**bundle.info, "action": {**bundle.info["action"], "config": action}}
    with write_dir(out, 0) as tmp:
        for item in bundle_dir.iterdir():
            if item.name not in ("bundle.json", "COMPLETE"):
                (shutil.copytree if item.is_dir() else shutil.copy2)(item, tmp / item.name)
        (tmp / "bundle.json").write_text(json.dumps(info, indent=2))
    return out


def main(argv: list[str]) -> int:
    source, out_root, *pairs = argv
    for spec in pairs:
        lo, hi, first = ([float(x) for x in spec.split(":")] + [1.0])[:3]
        gate = {"from_error_deg": lo, "full_error_deg": hi, "before_first_stride": first}
        print(gated_copy(Path(source), Path(out_root) / f"from{lo:g}-full{hi:g}-first{first:g}", gate))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
