"""The mode-aware baseline's confusion on walks (`ankle sensing modes`) as text and CSV."""

from __future__ import annotations

from agents.mode_aware import STANDING

# How a true stride label is scored: its mode; a speed change is level walking, a transition
# stride has no one right answer and is shown but not scored.
SCORED_AS = {"speed_change": "level", "transition": None}


def mode_of(estimate: str, class_modes: dict[str, str]) -> str:
    """The walk mode an estimated class stands for (STANDING is its own)."""
    return class_modes.get(estimate, estimate)


def confusion_lines(table: dict[str, dict[str, int]], class_modes: dict[str, str]) -> list[str]:
    """A markdown table: true label rows, estimated class columns, the share right per row."""
    columns = [*class_modes, STANDING]
    columns += sorted({e for row in table.values() for e in row} - set(columns))
    lines = [
        "| true \\\\ estimated | " + " | ".join(columns) + " | right |",
        "|---" * (len(columns) + 2) + "|",
    ]
    right_total = scored_total = 0
    for truth, row in table.items():
        n = sum(row.values())
        want = SCORED_AS.get(truth, truth)
        if want is None:
            right = "-"
        else:
            hits = sum(v for e, v in row.items() if mode_of(e, class_modes) == want)
            right_total, scored_total = right_total + hits, scored_total + n
            right = f"{100.0 * hits / n:.0f} %"
        lines.append(f"| {truth} | " + " | ".join(str(row.get(c, 0)) for c in columns) + f" | {right} |")
    if scored_total:
        share = 100.0 * right_total / scored_total
        lines += ["", f"mode right on {share:.1f} % of {scored_total} scored strides (level classes count "
                  "as level; a speed change as level; transition strides unscored)"]
    return lines


def confusion_csv(table: dict[str, dict[str, int]]) -> str:
    """modes.csv: true label, estimated class, strides."""
    rows = ["true_label,estimated,strides"]
    rows += [f"{t},{e},{n}" for t, row in table.items() for e, n in row.items()]
    return "\n".join(rows) + "\n"
