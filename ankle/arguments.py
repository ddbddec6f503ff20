"""argparse types and the help formatter every `ankle` command shares: each type refuses
a bad value as argparse expects, so the message names the option (exit 2)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path

from agents.project_config import DEFAULT_PROJECT_YAML


class DEFAULTS(argparse.ArgumentDefaultsHelpFormatter):
    """Help that shows an option's default, unless there is none to show (required, None,
    empty, or a flag): those say what they mean in their own text."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        default = action.default
        if (
            action.required
            or default is None
            or default is False
            or default is argparse.SUPPRESS
            or default == []
        ):
            return action.help
        return super()._get_help_string(action)


def integer(text: str) -> int:
    """int(text), refused as argparse expects (so that it names the option)."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def number(text: str) -> float:
    """float(text), refused as argparse expects (so that it names the option)."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


def positive_int(text: str) -> int:
    """An integer >= 1 (argparse names the option when this refuses)."""
    value = integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be at least 1")
    return value


def non_negative_int(text: str) -> int:
    """An integer >= 0: a seed (numpy refuses negative ones without naming the option)."""
    value = integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} must be an integer >= 0")
    return value


def positive_int_list(what: str, example: str) -> Callable[[str], list[int]]:
    """An argparse type for comma-separated integers >= 1 ('64,32' -> [64, 32]); `what` and
    `example` word its refusal."""

    def parse(text: str) -> list[int]:
        try:
            values = [int(v) for v in text.split(",")]
        except ValueError:
            values = []
        if not values or min(values) < 1:
            raise argparse.ArgumentTypeError(
                f"{text!r}: expected comma-separated {what} >= 1, e.g. {example}"
            )
        return values

    return parse


hidden_widths = positive_int_list("widths", "64,32")


def name_list(text: str) -> list[str]:
    """'a, b,' -> ['a', 'b']: comma-separated names, blanks dropped; at least one (an empty list
    would leave nothing to run)."""
    values = [v.strip() for v in text.split(",") if v.strip()]
    if not values:
        raise argparse.ArgumentTypeError(f"{text!r}: expected at least one comma-separated name")
    return values


def non_negative(text: str) -> float:
    """A finite number >= 0 (forces in N, drift, temperature swing, creep, noise)."""
    value = number(text)
    if not math.isfinite(value) or value < 0.0:
        raise argparse.ArgumentTypeError(f"{text}: must be a finite number >= 0")
    return value


def positive(text: str) -> float:
    """A finite number > 0 (a full scale, a speed threshold): NaN, inf, 0 and below mean nothing."""
    value = number(text)
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f"{text}: must be a finite number > 0")
    return value


def add_config_args(
    p: argparse.ArgumentParser,
    default: str | Path | None = DEFAULT_PROJECT_YAML,
    config_help: str = "YAML file (default: %(default)s)",
    example: str = "ankle.inertia_kg_m2=0.02",
) -> None:
    """--config FILE and the repeatable --set KEY=VALUE every configured command takes."""
    p.add_argument("--config", type=Path, default=default, help=config_help)
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override one value, e.g. --set {example} (repeatable)",
    )
