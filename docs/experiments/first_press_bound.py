"""How well can any of the shipped data teach a model to read session 014340's first press?

The cross-session recipe is trained three ways and scored on 014340's first press (the loaded
rows of its first loading): on 015037 alone (what leave-one-session-out does), on 015037 plus
014340's other nine presses, and on those nine presses alone. The last two use the held-out
session's own data, which a new session never offers, so their error on the first press is a
lower bound for the figure leave-one-session-out can reach. docs/sensing-cross-session.md
quotes the output.

    python docs/experiments/first_press_bound.py [SEED]
"""

from __future__ import annotations

import sys

import numpy as np

from agents.project_config import load_config
from sensing.datasets import Dataset, eflesh_recordings, load
from sensing.force_model import predict, train_force_model

PRESS_FRACTION_OF_PEAK = 0.05  # a row is part of a press above 5 % of the session's peak force


def press_index(force: np.ndarray) -> np.ndarray:
    """Per row, the number of the press it belongs to (runs of loaded rows), -1 between presses."""
    loaded = force > PRESS_FRACTION_OF_PEAK * force.max()
    starts = np.flatnonzero(np.diff(np.r_[0, loaded.astype(int)]) == 1)
    ends = np.flatnonzero(np.diff(np.r_[loaded.astype(int), 0]) == -1) + 1
    press = np.full(force.size, -1)
    for k, (start, end) in enumerate(zip(starts, ends)):
        press[start:end] = k
    return press


def rows(ds: Dataset, keep: np.ndarray) -> Dataset:
    """The rows `keep` of a session (their history windows and session ids kept)."""
    return Dataset(
        ds.time_s[keep], ds.force_N[keep], ds.channels_uT[keep], ds.session[keep], ds.force_unit,
        ds.previous_uT[keep],
    )


def main(seed: int) -> None:
    recipes = load_config("configs/paper.yaml").sensing.recipes
    recipe = recipes["cross-session"].model_copy(update={"seed": seed})
    sessions = {path.name.split("_")[1]: load(path) for path in eflesh_recordings()}
    held, other = sessions["014340"], sessions["015037"]
    press = press_index(held.force_N)
    first = press == 0
    full_scale = float(np.max(np.abs(held.force_N)))
    print(f"014340: {press.max() + 1} presses; full scale {full_scale:.0f} {held.force_unit}")
    for label, train in {
        "015037 only (leave-one-session-out)": other,
        "015037 + 014340's presses 2-10": Dataset.concatenate([other, rows(held, ~first)]),
        "014340's presses 2-10 only": rows(held, ~first),
    }.items():
        model, _, _ = train_force_model(train, recipe)
        error = predict(model, held) - held.force_N
        pct = 100.0 / full_scale
        first_pct = np.sqrt(np.mean(error[first] ** 2)) * pct
        others_pct = np.sqrt(np.mean(error[~first] ** 2)) * pct
        floor_pct = np.sqrt(np.sum(error[first] ** 2) / held.force_N.size) * pct
        print(
            f"{label}: first press {first_pct:.2f} % FS, the other rows {others_pct:.2f} % FS; "
            f"the session with every other row perfect {floor_pct:.2f} % FS",
            flush=True,
        )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 0)
