"""Continuous walks: segments of gait modes joined by transition strides, as stride tables.

A walk is a list of segments (`WalkSegment`: a mode, a speed for level walking, strides or,
standing, seconds), fixed or drawn from a Markov chain (`WalkChain`). `expand` turns it into
one `StrideSpec` per stride, `WalkLibrary.plan` into one packed curve row per stride (the
row `AnkleBatch` draws that stride from) and a label per stride (`STRIDE_LABELS`), which the
simulator keeps as the truth of every control step. Where each mode's strides come from:

- level: the configured gait dataset's speed conditions at the segment's speed (Bovi et al.
  2011's XS..L by default: the only level data measured at several speeds);
- ramp_ascent, ramp_descent, stairs_ascent, stairs_descent: Camargo et al. 2021's pooled means;
- toe_walking, heel_walking: Bovi et al. 2011's Toe and Heel tasks;
- stand: `standing_curves`: the foot placed, both modules loaded, near-zero ankle torque and no
  heel strike for the segment's seconds, then lifted off for a swing.

Between two segments of different modes comes one transition stride (docs/walks.md): Camargo's
pooled transition curves between level walking and a ramp or stairs (the transitions GT21
recorded), Reznick et al. 2021's speed-change stride between level segments at two speeds,
and a crossfade over one stride between modes that no recording joins but that follow each
other on real terrain (a ramp into stairs the same way, toe or heel walking and level). A
standing segment needs none: its placement and lift-off are the transition. Other pairs (up
straight into down, stairs down into a ramp up) are refused: no data covers them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import get_args

import numpy as np

from envs.env_config import WalkChain, WalkConfig, WalkMode, WalkSegment
from envs.gait import GaitModel
from envs.gait_dataset import BOVI_DIR, GAIT_DATA_DIR, PCT_GRID, TaskCurves, cop_from_moment, load_dataset
from envs.gait_derive import SWING_S

WALK_MODES: tuple[str, ...] = get_args(WalkMode)
# Every stride's label: its mode, or one of the two kinds of transition stride.
STRIDE_LABELS: tuple[str, ...] = (*WALK_MODES, "transition", "speed_change")
NOT_A_WALK = -1  # the label of every stride of a scenario set that is not a walk
CAMARGO_DIR = GAIT_DATA_DIR / "camargo2021"
REZNICK_DIR = GAIT_DATA_DIR / "reznick2021"
SOURCES = {  # mode: (dataset folder, condition); level comes from the configured gait model
    "ramp_ascent": (CAMARGO_DIR, "ramp_ascent"),
    "ramp_descent": (CAMARGO_DIR, "ramp_descent"),
    "stairs_ascent": (CAMARGO_DIR, "stairs_ascent"),
    "stairs_descent": (CAMARGO_DIR, "stairs_descent"),
    "toe_walking": (BOVI_DIR, "Toe"),
    "heel_walking": (BOVI_DIR, "Heel"),
}
CAMARGO_TRANSITION = (CAMARGO_DIR, "transition")
REZNICK_SPEED_CHANGE = (REZNICK_DIR, "speed_change")
# Pairs (either order) joined by Camargo's transition curves, and by a crossfade.
CAMARGO_PAIRS = {
    frozenset(("level", m)) for m in ("ramp_ascent", "ramp_descent", "stairs_ascent", "stairs_descent")
}
BLEND_PAIRS = {
    frozenset(p) for p in (
        ("ramp_ascent", "stairs_ascent"), ("ramp_descent", "stairs_descent"), ("level", "toe_walking"),
        ("level", "heel_walking"), ("toe_walking", "heel_walking"),
    )
}
# Standing: the vertical force on the prosthetic foot (both feet share the weight), the time
# the foot takes to be loaded or unloaded, and the small plantarflexor moment of quiet standing
# (the CoP a little ahead of the ankle, so the forefoot module carries some of the load too).
STAND_LOAD_BW = 0.5
STAND_PLACEMENT_S = 0.1
STAND_MOMENT_NM_PER_KG = 0.02


def transition_kind(a: WalkSegment, b: WalkSegment) -> str | None:
    """How segment b follows segment a: None (no transition stride), "camargo", "blend" or
    "speed_change"; ValueError if no data covers the pair."""
    if a.mode == b.mode:
        return "speed_change" if a.mode == "level" and a.speed_m_s != b.speed_m_s else None
    if "stand" in (a.mode, b.mode):
        return None
    pair = frozenset((a.mode, b.mode))
    if pair in CAMARGO_PAIRS:
        return "camargo"
    if pair in BLEND_PAIRS:
        return "blend"
    joined = {m for p in CAMARGO_PAIRS | BLEND_PAIRS if a.mode in p for m in p}
    covered = sorted(joined - {a.mode} | {"stand"})
    raise ValueError(
        f"no data covers a transition from {a.mode} to {b.mode}; after {a.mode} a walk may go to "
        f"{', '.join(covered)} (or stay)"
    )


@dataclass(frozen=True)
class StrideSpec:
    """One stride of a walk: its label, the segment(s) it comes from (a transition: the one
    before and the one after) and the seconds of a standing segment."""

    label: str
    before: WalkSegment
    after: WalkSegment | None = None


def expand(segments: list[WalkSegment]) -> list[StrideSpec]:
    """One spec per stride: each segment's strides (standing: one), a transition stride
    between segments that need one (`transition_kind`)."""
    specs: list[StrideSpec] = []
    for k, seg in enumerate(segments):
        if k:
            kind = transition_kind(segments[k - 1], seg)
            if kind is not None:
                label = "speed_change" if kind == "speed_change" else "transition"
                specs.append(StrideSpec(label, segments[k - 1], seg))
        specs += [StrideSpec(seg.mode, seg)] * (1 if seg.mode == "stand" else int(seg.strides or 0))
    return specs


def check_segments(segments: list[WalkSegment]) -> None:
    """ValueError naming the segment whose transition no data covers."""
    for k in range(1, len(segments)):
        try:
            transition_kind(segments[k - 1], segments[k])
        except ValueError as exc:
            raise ValueError(f"walk segment {k} ({segments[k].mode}) after segment {k - 1}: {exc}") from None


def check_chain(chain: WalkChain) -> None:
    """ValueError naming the chain's first step that no data covers (a level-to-level step
    is a change of speed)."""
    for mode, weights in chain.next.items():
        for to in weights:
            a, b = (WalkSegment(mode=m, seconds=1.0) if m == "stand" else WalkSegment(mode=m, strides=1)
                    for m in (mode, to))
            try:
                transition_kind(a, b)
            except ValueError as exc:
                raise ValueError(f"next.{mode}.{to}: {exc}") from None


def walk_length(walk: WalkConfig) -> int:
    """Strides in each episode of the walk (a fixed walk's expanded, a chain's `strides`)."""
    return walk.chain.strides if walk.chain is not None else len(expand(walk.segments or []))


def draw_segments(chain: WalkChain, rng: np.random.Generator) -> list[WalkSegment]:
    """A random walk of at least `chain.strides` strides (the plan keeps the first that many)."""
    segments: list[WalkSegment] = []
    mode = chain.start
    while len(expand(segments)) < chain.strides:
        if mode == "stand":
            lo, hi = chain.stand_seconds
            segments.append(WalkSegment(mode="stand", seconds=round(float(rng.uniform(lo, hi)), 2)))
        else:
            fewest, most = chain.dwell_strides[mode]
            speed = None
            if mode == "level":
                lo, hi = chain.level_speed_m_s
                speed = round(float(rng.uniform(lo, hi)), 2)
            strides = int(rng.integers(fewest, most + 1))
            segments.append(WalkSegment(mode=mode, speed_m_s=speed, strides=strides))
        names = list(chain.next[mode])
        weights = np.array([chain.next[mode][m] for m in names])
        mode = names[int(rng.choice(len(names), p=weights / weights.sum()))]
    return segments


def standing_curves(seconds: float, foot_length_m: float, ankle_fraction: float) -> TaskCurves:
    """A standing segment as one pseudo-stride of seconds + SWING_S: the foot placed and
    loaded with STAND_LOAD_BW within STAND_PLACEMENT_S, held still (reference 0 deg, moment
    STAND_MOMENT_NM_PER_KG per body weight carried) and unloaded at the end, then a swing."""
    duration_s = seconds + SWING_S
    t_s = PCT_GRID * duration_s / 100.0
    ramp_in = np.clip(t_s / STAND_PLACEMENT_S, 0.0, 1.0)
    ramp_out = np.clip((seconds - t_s) / STAND_PLACEMENT_S, 0.0, 1.0)
    fz = STAND_LOAD_BW * ramp_in * ramp_out
    moment = STAND_MOMENT_NM_PER_KG * fz / STAND_LOAD_BW
    zeros = np.zeros(PCT_GRID.size)
    return TaskCurves(
        angle_deg=zeros, angle_sd_deg=zeros, moment_Nm_per_kg=moment, moment_sd_Nm_per_kg=zeros,
        grf_vertical_bw=fz, grf_vertical_sd_bw=zeros, stride_time_s=duration_s, stride_time_sd_s=0.0,
        stance_pct=100.0 * seconds / duration_s, walking_speed_m_s=0.0,
        cop_fraction=cop_from_moment(moment, fz, foot_length_m, ankle_fraction),
    )


def crossfade(a: TaskCurves, b: TaskCurves) -> TaskCurves:
    """One stride that starts as `a` and ends as `b`: every curve weighted (1 - p, p) at p of
    the cycle, timing and speed the mean of the two."""
    w = PCT_GRID / 100.0
    mix = {}
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if x is None or y is None:
            mix[name] = None
        elif np.ndim(x):
            both = np.isfinite(x) & np.isfinite(y)
            mix[name] = np.where(both, (1.0 - w) * np.nan_to_num(x) + w * np.nan_to_num(y), np.nan)
        else:
            mix[name] = 0.5 * (x + y)
    return TaskCurves(**mix)


class WalkLibrary:
    """Packed stride rows of every mode and transition, for one gait model (its level data,
    its CoP model and sensor positions); rows are cached, so a batch of walks costs little."""

    def __init__(self, gait: GaitModel) -> None:
        self.gait = gait
        self.cop = gait.cfg.cop
        self._rows: dict[tuple, np.ndarray] = {}

    def _source(self, folder_condition: tuple) -> TaskCurves:
        folder, condition = folder_condition
        return load_dataset(folder, self.cop.foot_length_m, self.cop.ankle_fraction).curves[condition]

    def curves(self, seg: WalkSegment, subject_speed_m_s: float) -> TaskCurves:
        """A segment's steady strides (level at its speed, else the subject's)."""
        if seg.mode == "level":
            speed = seg.speed_m_s if seg.speed_m_s is not None else subject_speed_m_s
            if np.isnan(speed):
                return self.gait.curves_at(None)
            self.gait.check_speed(float(speed), "walk: level speed_m_s")
            return self.gait.curves_at(float(speed))
        if seg.mode == "stand":
            return standing_curves(float(seg.seconds or 0.0), self.cop.foot_length_m, self.cop.ankle_fraction)
        return self._source(SOURCES[seg.mode])

    def row(self, spec: StrideSpec, subject_speed_m_s: float) -> np.ndarray:
        """The packed curves (GaitModel.pack) of one stride of a walk (cached)."""
        key = (spec.label, _key(spec.before), _key(spec.after), subject_speed_m_s)
        if key not in self._rows:
            self._rows[key] = self._row(spec, subject_speed_m_s)
        return self._rows[key]

    def _row(self, spec: StrideSpec, subject_speed_m_s: float) -> np.ndarray:
        before = self.curves(spec.before, subject_speed_m_s)
        if spec.after is None:
            return self.gait.pack(before)
        after = self.curves(spec.after, subject_speed_m_s)
        kind = transition_kind(spec.before, spec.after)
        if kind == "blend":
            return self.gait.pack(crossfade(before, after))
        source = self._source(CAMARGO_TRANSITION if kind == "camargo" else REZNICK_SPEED_CHANGE)
        timing = {  # a transition stride takes as long as its neighbours' mean
            "stride_time_s": 0.5 * (before.stride_time_s + after.stride_time_s),
            "stride_time_sd_s": 0.5 * (before.stride_time_sd_s + after.stride_time_sd_s),
        }
        return self.gait.pack(dataclasses.replace(source, **timing))

    def plan(self, segments: list[WalkSegment], strides: int, subject_speed_m_s: float) -> WalkPlan:
        """The first `strides` strides of a walk as rows and labels."""
        specs = expand(segments)[:strides]
        rows = np.stack([self.row(s, float(subject_speed_m_s)) for s in specs])
        labels = np.array([STRIDE_LABELS.index(s.label) for s in specs], dtype=np.int64)
        return WalkPlan(rows, labels, tuple(segments))


def _key(seg: WalkSegment | None) -> tuple | None:
    return None if seg is None else (seg.mode, seg.speed_m_s, seg.seconds)


@dataclass(frozen=True)
class WalkPlan:
    """One ankle's walk: a packed curve row (GaitModel.pack) and a label (index into
    STRIDE_LABELS) per stride, and the segments it was made of."""

    rows: np.ndarray
    labels: np.ndarray
    segments: tuple[WalkSegment, ...]

    @property
    def strides(self) -> int:
        return int(self.labels.size)


def draw_plan(
    library: WalkLibrary, walk: WalkConfig, rng: np.random.Generator, subject_speed_m_s: float
) -> WalkPlan:
    """An episode's walk: the fixed segments, or a chain's draw from the episode generator."""
    segments = walk.segments if walk.chain is None else draw_segments(walk.chain, rng)
    return library.plan(list(segments or []), walk_length(walk), subject_speed_m_s)
