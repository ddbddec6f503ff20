"""Sign, unit and side conventions of a lab's ankle curves: stated or detected, always checked.

The dataset format wants the angle in degrees with dorsiflexion positive and the internal
plantarflexor moment positive, per kg. Labs differ: OpenSim's inverse dynamics writes the
generalised force along `ankle_angle_r` (dorsiflexion positive), so the internal plantarflexor
moment is negative there; Plug-in Gait writes the internal plantarflexor moment positive in
N mm/kg. Each convention is stated by the user or detected, and a stated one is checked against
the file, on every stride, with physiology that holds for walking:

- unit: over a stride the ankle moves 8..90 deg (0.14..1.6 rad); the peak moment is 0.4..4 N m
  per kg of body mass;
- moment sign: in the second half of stance (push-off) the mean moment is plantarflexor;
- dorsiflexion sign: from the push-off peak of the moment to foot off the ankle plantarflexes
  (by at least 3 deg to count);
- side: in the foot's swing the ankle moment is small (mean |M| below 30 % of its stance mean),
  so events of the other foot, or the other foot's curves, do not pass.

A stated convention the file contradicts, or one that cannot be detected, stops the import with
one line naming the option, what the file shows and at which stride.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from envs.gait_dataset import PCT_GRID
from envs.gait_events import Stride
from envs.opensim_storage import LabFileError

ANGLE_UNITS = {"deg": 1.0, "rad": 180.0 / math.pi}
ANGLE_RANGE_DEG = (8.0, 90.0)
# unit: (factor to N m, per kg already)
MOMENT_UNITS = {
    "Nm": (1.0, False),
    "Nm_per_kg": (1.0, True),
    "Nmm": (1e-3, False),
    "Nmm_per_kg": (1e-3, True),
}
PEAK_MOMENT_NM_PER_KG = (0.4, 4.0)
ANGLE_POSITIVE = ("dorsiflexion", "plantarflexion")
MOMENT_POSITIVE = ("plantarflexor", "dorsiflexor")
MOMENT_FRAMES = ("internal", "external")
MIN_PUSH_OFF_DEG = 3.0
MIN_PUSH_OFF_NM_PER_KG = 0.1
MAX_SWING_SHARE = 0.3


def _check_choice(value: str | None, allowed: tuple[str, ...] | dict, option: str) -> None:
    if value is not None and value not in allowed:
        raise LabFileError(f"{option} {value!r}: allowed: {', '.join(allowed)}")


@dataclass(frozen=True)
class Conventions:
    """What the user states (None: detect). `moment_units_declared` lists the units the file's
    own declaration allows (a C3D's "Nmm" may be per kg or not; None: any)."""

    angle_unit: str | None = None
    angle_positive: str | None = None
    moment_unit: str | None = None
    moment_positive: str | None = None
    moment_frame: str | None = None
    moment_units_declared: tuple[str, ...] | None = None
    angle_unit_declared: bool = False  # the unit is the file's own (inDegrees, ANGLE_UNITS)

    def __post_init__(self) -> None:  # a stated value is one of its choices before any file is read
        _check_choice(self.angle_unit, ANGLE_UNITS, "--angle-unit")
        _check_choice(self.angle_positive, ANGLE_POSITIVE, "--angle-positive")
        _check_choice(self.moment_unit, MOMENT_UNITS, "--moment-unit")
        _check_choice(self.moment_positive, MOMENT_POSITIVE, "--moment-positive")
        _check_choice(self.moment_frame, MOMENT_FRAMES, "--moment-frame")


@dataclass(frozen=True)
class Resolved:
    """The factors that bring the file's curves to the format, and how each was decided."""

    angle_factor: float  # deg of dorsiflexion per file unit
    moment_factor: float  # N m/kg of internal plantarflexor moment per file unit (mass applied)
    notes: tuple[str, ...]


def _stride_at(stride: Stride) -> str:
    return f"the stride at {stride.start_s:.3f} s"


def _decide(option: str, stated: str | None, fits: list[tuple[Stride, list[str]]], what: str) -> str:
    """The one value every stride fits (and the stated one, if stated)."""
    for stride, ok in fits:
        if stated is not None and stated not in ok:
            shown = f"it looks like {' or '.join(ok)}" if ok else "no unit fits"
            raise LabFileError(f"{option} {stated}: {what} at {_stride_at(stride)}: {shown}")
    if stated is not None:
        return stated
    common = set.intersection(*(set(ok) for _, ok in fits))
    if len(common) != 1:
        stride = fits[0][0]
        found = " or ".join(sorted(common)) if common else "none"
        raise LabFileError(
            f"{option}: cannot be detected ({what} at {_stride_at(stride)} fits {found}); state it"
        )
    return common.pop()


def resolve(conv: Conventions, strides: list[Stride], mass_kg: float) -> Resolved:
    """The angle and moment factors for `strides` (raw curves "angle", "moment"), each
    convention stated or detected and checked on every stride (see module doc)."""
    angle_unit, angle_note = _angle_unit(conv, strides)
    magnitude, unit_note = _moment_magnitude(conv, strides, mass_kg)
    sign, sign_note = _moment_sign(conv, strides, magnitude)
    unit = ANGLE_UNITS[angle_unit]
    angle_positive, positive_note = _angle_positive(conv, strides, unit, sign * magnitude)
    angle_factor = unit * (1.0 if angle_positive == "dorsiflexion" else -1.0)
    return Resolved(angle_factor, sign * magnitude, (angle_note, unit_note, sign_note, positive_note))


def _angle_unit(conv: Conventions, strides: list[Stride]) -> tuple[str, str]:
    """The angle's unit: the one whose range over every stride is a walking ankle's."""
    lo, hi = ANGLE_RANGE_DEG
    fits = [
        (s, [u for u, f in ANGLE_UNITS.items() if lo <= float(np.ptp(s.curves["angle"])) * f <= hi])
        for s in strides
    ]
    span = float(np.ptp(strides[0].curves["angle"]))
    unit = _decide("--angle-unit", conv.angle_unit, fits, f"the angle spans {span:.3g} over a stride")
    how = "the file's, checked" if conv.angle_unit_declared else "stated" if conv.angle_unit else "detected"
    return unit, f"angle unit {unit} ({how})"


def _moment_magnitude(conv: Conventions, strides: list[Stride], mass_kg: float) -> tuple[float, str]:
    """N m/kg per file unit: the unit (among those the file allows) whose peak moment on every
    stride is a walking ankle's."""
    allowed = conv.moment_units_declared or tuple(MOMENT_UNITS)
    lo, hi = PEAK_MOMENT_NM_PER_KG

    def per_kg(unit: str) -> float:
        factor, already_per_kg = MOMENT_UNITS[unit]
        return factor / (1.0 if already_per_kg else mass_kg)

    peaks = [float(np.max(np.abs(s.curves["moment"]))) for s in strides]
    fits = [(s, [u for u in allowed if lo <= peak * per_kg(u) <= hi]) for s, peak in zip(strides, peaks)]
    what = f"the peak moment {peaks[0]:.3g} for {mass_kg:g} kg"
    unit = _decide("--moment-unit", conv.moment_unit, fits, what)
    return per_kg(unit), f"moment unit {unit} ({'stated' if conv.moment_unit else 'detected'})"


def _moment_sign(conv: Conventions, strides: list[Stride], magnitude: float) -> tuple[float, str]:
    """+1 when the file's moment is the internal plantarflexor one, -1 when negated: the
    push-off (second half of stance) is plantarflexor; a stated sign is checked against it."""
    signs = []
    for s in strides:
        late = (s.stance_pct / 2 <= PCT_GRID) & (s.stance_pct >= PCT_GRID)
        push = float(np.mean(s.curves["moment"][late])) * magnitude
        if abs(push) < MIN_PUSH_OFF_NM_PER_KG:
            raise LabFileError(
                f"moment sign: the push-off moment at {_stride_at(s)} is {push:+.2f} N m/kg, too small "
                "to tell plantarflexor from dorsiflexor; is this walking, and the moment of this ankle?"
            )
        signs.append((s, 1.0 if push > 0 else -1.0, push))
    detected = {sign for _, sign, _ in signs}
    if len(detected) > 1:
        (s1, _, p1), (s2, _, p2) = signs[0], next(x for x in signs if x[1] != signs[0][1])
        raise LabFileError(
            f"moment sign: push-off {p1:+.2f} at {_stride_at(s1)} but {p2:+.2f} at {_stride_at(s2)}"
        )
    sign = detected.pop()
    if conv.moment_positive is None and conv.moment_frame is None:
        found = "positive" if sign > 0 else "negative"
        return sign, f"internal plantarflexor moment {found} in the file (detected at push-off)"
    positive = conv.moment_positive or "plantarflexor"
    frame = conv.moment_frame or "internal"
    stated = (1.0 if positive == "plantarflexor" else -1.0) * (1.0 if frame == "internal" else -1.0)
    if stated != sign:
        s, _, push = signs[0]
        raise LabFileError(
            f"--moment-positive {positive} --moment-frame {frame}: the file contradicts it: the push-off "
            f"moment at {_stride_at(s)} is {push:+.2f} N m/kg, so its internal plantarflexor moment is "
            f"{'positive' if sign > 0 else 'negative'}"
        )
    return sign, f"moment {frame}, {positive} positive (stated, checked at push-off)"


def _angle_positive(
    conv: Conventions, strides: list[Stride], unit: float, moment_factor: float
) -> tuple[str, str]:
    """Which way the angle is positive: from the moment's push-off peak to foot off the ankle
    plantarflexes; a stated direction is checked against it."""
    found = []
    for s in strides:
        stance = s.stance_pct >= PCT_GRID
        peak = int(np.argmax(np.where(stance, s.curves["moment"] * moment_factor, -np.inf)))
        off = int(np.clip(round(s.stance_pct), 0, PCT_GRID.size - 1))
        change = float(s.curves["angle"][off] - s.curves["angle"][peak]) * unit
        if abs(change) < MIN_PUSH_OFF_DEG:
            if conv.angle_positive is None:
                raise LabFileError(
                    f"--angle-positive: cannot be detected: the ankle moves {change:+.1f} deg from the "
                    f"push-off peak to foot off at {_stride_at(s)}; state it"
                )
            continue
        found.append((s, "dorsiflexion" if change < 0 else "plantarflexion", change))
    for s, positive, change in found:
        if positive != found[0][1] or (conv.angle_positive and positive != conv.angle_positive):
            expected = conv.angle_positive or found[0][1]
            raise LabFileError(
                f"--angle-positive {expected}: the file contradicts it: the ankle moves {change:+.1f} deg "
                f"from the push-off peak to foot off at {_stride_at(s)} (push-off plantarflexes)"
            )
    angle_positive = conv.angle_positive or found[0][1]
    how = "stated" if conv.angle_positive else "detected"
    return angle_positive, f"{angle_positive} positive ({how}, checked at push-off)"


def check_side(strides: list[Stride], side: str, events_source: str) -> None:
    """The moment is this foot's and the events are too: small in swing, large in stance."""
    for s in strides:
        moment = s.curves["moment"]
        stance = s.stance_pct > PCT_GRID
        share = float(np.mean(np.abs(moment[~stance])) / max(np.mean(np.abs(moment[stance])), 1e-12))
        if share > MAX_SWING_SHARE:
            raise LabFileError(
                f"side {side}: the ankle moment in swing is {100 * share:.0f} % of its stance mean at "
                f"{_stride_at(s)} (at most {100 * MAX_SWING_SHARE:.0f} %): the events ({events_source}) "
                "and the curves are not of the same foot"
            )
