"""Result tables for README and the docs site, rendered from committed results files, never
typed by hand.

A results folder `docs/results/NAME/` holds `results.csv` as `ankle compare` wrote it and
`command.txt`, the command that made it. A page asks for a table with a pair of markers:

    <!-- results:NAME -->
    ...(replaced)...
    <!-- /results:NAME -->

and this script writes, between them, each controller's RMSE 10-55 % [deg] per scenario set
(the mean over the set's scenario seeds of each seed's mean over its strides), followed by the
command. `<!-- results-by-mode:NAME -->` gives a walk set's table per mode instead (each
controller's RMSE over the mode's own window, mean over all strides of that mode, as compare's
summary.md), and `<!-- summary:NAME -->` the folder's summary.md whole (the tables a command
other than compare wrote, such as `ankle sensing events`, with its command). `--check`
changes nothing and exits 1 when a page is stale (`make docs` runs it).
`--collect DIR NAME` copies a compare run's results.csv into docs/results/NAME/ (its
command.txt is written by hand). A missing results file or closing marker is one line, exit 2.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
METRIC = "rmse_10_55_deg"


def rmse_by_set(results_csv: Path) -> tuple[list[str], list[str], dict[tuple[str, str], float]]:
    """(controllers, scenario sets, {(controller, set): mean over seeds of the seed's mean})."""
    strides: dict[tuple[str, str, str], list[float]] = defaultdict(list)
    with results_csv.open(newline="") as f:
        for row in csv.DictReader(f):
            strides[row["controller"], row["scenario"], row["seed"]].append(float(row[METRIC]))
    seed_means: dict[tuple[str, str], list[float]] = defaultdict(list)
    for (controller, scenario, _seed), values in strides.items():
        seed_means[controller, scenario].append(sum(values) / len(values))
    controllers = list(dict.fromkeys(c for c, _ in seed_means))
    sets = list(dict.fromkeys(s for _, s in seed_means))
    return controllers, sets, {k: sum(v) / len(v) for k, v in seed_means.items()}


def best_in_bold(row: list[float | None]) -> list[str]:
    """A table row's cells to two decimals, its lowest in bold, "-" where a value is missing."""
    best = min(v for v in row if v is not None)
    return ["-" if v is None else (f"**{v:.2f}**" if v == best else f"{v:.2f}") for v in row]


def render(name: str) -> str:
    folder = RESULTS / name
    controllers, sets, mean = rmse_by_set(folder / "results.csv")
    command = (folder / "command.txt").read_text().strip()
    lines = [
        "| set | " + " | ".join(f"`{c}`" for c in controllers) + " |",
        "|---|" + "---|" * len(controllers),
    ]
    for s in sets:
        lines.append(f"| {s} | " + " | ".join(best_in_bold([mean.get((c, s)) for c in controllers])) + " |")
    lines += [
        "",
        f"RMSE 10-55 % [deg], mean over each set's scenario seeds; bold: the set's best. Made by "
        f"`{command}` (docs/results/{name}/results.csv; `python scripts/results_tables.py` renders it).",
    ]
    return "\n".join(lines)


MODE_METRIC = "rmse_mode_deg"
MODE_ORDER = (
    "level", "ramp_ascent", "ramp_descent", "stairs_ascent", "stairs_descent", "stand", "toe_walking",
    "heel_walking", "transition", "speed_change",
)


def render_by_mode(name: str) -> str:
    """Each controller's mean RMSE over the mode's window per mode of a walk set's strides."""
    folder = RESULTS / name
    values: dict[tuple[str, str], list[float]] = defaultdict(list)
    with (folder / "results.csv").open(newline="") as f:
        for row in csv.DictReader(f):
            if row.get("mode"):
                values[row["controller"], row["mode"]].append(float(row[MODE_METRIC]))
    controllers = list(dict.fromkeys(c for c, _ in values))
    modes = sorted({m for _, m in values}, key=lambda m: (MODE_ORDER.index(m) if m in MODE_ORDER else 99, m))
    mean = {k: sum(v) / len(v) for k, v in values.items()}
    lines = [
        "| mode | strides | " + " | ".join(f"`{c}`" for c in controllers) + " |",
        "|---|---|" + "---|" * len(controllers),
    ]
    for m in modes:
        cells = best_in_bold([mean.get((c, m)) for c in controllers])
        lines.append(f"| {m} | {len(values[controllers[0], m])} | " + " | ".join(cells) + " |")
    command = (folder / "command.txt").read_text().strip()
    lines += [
        "",
        f"RMSE over each mode's window [deg], mean over the strides of that mode; bold: the mode's "
        f"best. Made by `{command}` (docs/results/{name}/results.csv; `python scripts/results_tables.py`).",
    ]
    return "\n".join(lines)


def render_summary(name: str) -> str:
    return (RESULTS / name / "summary.md").read_text().strip()


RENDERERS = {"results": render, "results-by-mode": render_by_mode, "summary": render_summary}


def refresh(text: str) -> str:
    out, rest = [], text
    while True:
        found = [(rest.find(f"<!-- {kind}:"), kind) for kind in RENDERERS]
        found = [(k, kind) for k, kind in found if k >= 0]
        if not found:
            break
        start, kind = min(found)
        head_end = rest.index("-->", start) + 3
        name = rest[start + len(f"<!-- {kind}:") : head_end - 3].strip()
        close = f"<!-- /{kind}:{name} -->"
        end = rest.find(close, head_end)
        if end < 0:
            raise ValueError(f"<!-- {kind}:{name} --> has no {close} after it")
        out.append(rest[:head_end] + "\n" + RENDERERS[kind](name) + "\n")
        rest = rest[end:]
    return "".join(out) + rest


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if a page is stale")
    parser.add_argument("--collect", nargs=2, metavar=("COMPARE_DIR", "NAME"), default=None)
    args = parser.parse_args(argv)
    if args.collect:
        src, name = Path(args.collect[0]), args.collect[1]
        (RESULTS / name).mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src / "results.csv", RESULTS / name / "results.csv")
    stale = []
    for page in PAGES:
        text = page.read_text()
        try:
            new = refresh(text)
        except (OSError, ValueError) as exc:  # a missing results file or marker: one line, exit 2
            print(f"results_tables: {page.relative_to(ROOT)}: {exc}", file=sys.stderr)
            return 2
        if new != text:
            stale.append(page.relative_to(ROOT))
            if not args.check:
                page.write_text(new)
    if args.check and stale:
        print(f"results_tables: stale tables in {', '.join(map(str, stale))}: run "
              "`python scripts/results_tables.py`", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
