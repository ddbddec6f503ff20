"""Typed, validated configuration of the ankle model, damper, servo, gait input and integrator.

Every field carries its unit in its name. Values the paper gives are marked "paper"; the others
are estimates whose reason is written in `configs/paper.yaml` beside each value.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from configs.schema import Range, RelPath, StrictModel, short_repr


class EndStopConfig(StrictModel):
    """Mechanical stops of the ankle joint, modelled as a stiff unilateral spring with damping."""

    enabled: bool = True
    plantarflexion_deg: float = Field(0.0, ge=-60.0, le=60.0)
    dorsiflexion_deg: float = Field(25.0, ge=-60.0, le=60.0)
    stiffness_Nm_per_rad: float = Field(5000.0, gt=0.0)
    damping_Nms_per_rad: float = Field(10.0, ge=0.0)

    @model_validator(mode="after")
    def _ordered(self) -> EndStopConfig:
        if self.plantarflexion_deg >= self.dorsiflexion_deg:
            raise ValueError(
                f"ankle.end_stops: plantarflexion_deg ({self.plantarflexion_deg}) must be below "
                f"dorsiflexion_deg ({self.dorsiflexion_deg})"
            )
        return self


class AnkleConfig(StrictModel):
    """Reduced-order linkage (paper eqs. 1-8): links a = |AB|, h = |BC|, spring, preload, inertia."""

    link_a_m: float = Field(0.10, gt=0.0, le=1.0)
    link_h_m: float = Field(0.10, gt=0.0, le=1.0)
    inertia_kg_m2: float = Field(0.01, gt=0.0, le=10.0)
    spring_k_N_per_m: float = Field(2000.0, ge=0.0)
    preload_N: float = Field(20.0, ge=0.0)
    end_stops: EndStopConfig = EndStopConfig()


# The prototype valve's adjustment range (paper): the default of `DamperConfig.adjustment_max_deg`
# and the bound of every valve-degree setting in the configuration.
VALVE_RANGE_DEG = 270.0


class DamperConfig(StrictModel):
    """Damping fit b(phi) = A exp(k phi) + c over the valve adjustment angle phi (paper eq. 9)."""

    fit_A_Ns_per_m: float = Field(74.41, gt=0.0)
    fit_k_per_deg: float = Field(0.02556, gt=0.0)
    fit_c_Ns_per_m: float = Field(310.47, ge=0.0)
    adjustment_max_deg: float = Field(VALVE_RANGE_DEG, gt=0.0, le=360.0)


class ServoGeometry(StrictModel):
    """A servo's travel (servo degrees, centred on 0) and the gear to the valve: what maps a
    command onto the damper, in the model and on the prototype (hardware.hardware_config)."""

    travel_deg: float = Field(120.0, gt=0.0, le=180.0)
    gear_ratio: float = Field(2.25, gt=0.0)  # valve degrees per servo degree

    @property
    def min_deg(self) -> float:
        return -0.5 * self.travel_deg

    @property
    def max_deg(self) -> float:
        return 0.5 * self.travel_deg


class ServoConfig(ServoGeometry):
    """Micro servo turning the damper valve through a gear: travel, gear, speed and latency."""

    slew_deg_per_s: float = Field(400.0, gt=0.0)
    latency_s: float = Field(0.02, ge=0.0, le=0.5)


class IntegratorConfig(StrictModel):
    """Control rate (one row of trajectory.csv per control step) and the integrator sub-step."""

    control_rate_hz: float = Field(100.0, gt=0.0, le=10000.0)
    step_s: float = Field(0.001, gt=0.0, le=0.05)

    @property
    def control_dt_s(self) -> float:
        return 1.0 / self.control_rate_hz

    @property
    def substeps(self) -> int:
        """Integrator sub-steps per control step (the control period rounded to whole steps)."""
        return max(1, round(self.control_dt_s / self.step_s))


class CopConfig(StrictModel):
    """Centre-of-pressure progression (fraction of foot length against fraction of stance) and
    the two sensing modules' positions, used to split the vertical force by the lever rule."""

    stance_fraction: list[float] = [0.0, 0.15, 0.80, 1.0]
    cop_fraction: list[float] = [0.075, 0.30, 0.725, 0.90]
    rear_sensor_fraction: float = Field(0.15, ge=0.0, le=1.0)
    fore_sensor_fraction: float = Field(0.70, ge=0.0, le=1.0)
    # For datasets without forces, the CoP follows the moment about the ankle (docs/gait-datasets.md):
    foot_length_m: float = Field(0.26, gt=0.1, le=0.4)  # ~0.152 x body height (1.71 m)
    ankle_fraction: float = Field(0.22, gt=0.0, lt=1.0)  # ankle joint above 22 % of the foot from the heel

    @model_validator(mode="after")
    def _consistent(self) -> CopConfig:
        if len(self.stance_fraction) != len(self.cop_fraction) or len(self.stance_fraction) < 2:
            raise ValueError("gait.cop: stance_fraction and cop_fraction need the same length >= 2")
        if any(b <= a for a, b in zip(self.stance_fraction, self.stance_fraction[1:])):
            raise ValueError(f"gait.cop.stance_fraction={self.stance_fraction}: must increase")
        if self.rear_sensor_fraction >= self.fore_sensor_fraction:
            raise ValueError(
                f"gait.cop.rear_sensor_fraction={self.rear_sensor_fraction}: must be below "
                f"fore_sensor_fraction={self.fore_sensor_fraction}"
            )
        return self


class GaitConfig(StrictModel):
    """Gait input: a gait dataset's curves (Bovi et al. 2011 by default) scaled to a subject,
    optionally with a user's own torque or reference curve."""

    dataset: RelPath | None = None  # a gait dataset folder (envs/gait_dataset.py); None: Bovi 2011
    body_mass_kg: float = Field(75.0, gt=20.0, le=250.0)
    subject_height_m: float = Field(1.71, gt=1.0, le=2.5)
    task: str = "Natural"  # the dataset condition walked when no walking speed is given
    walking_speed_m_s: float | None = Field(None, gt=0.0, le=5.0)
    stride_variability: float = Field(0.0, ge=0.0, le=3.0)
    torque_csv: RelPath | None = None
    torque_unit: Literal["Nm", "Nm_per_kg"] = "Nm_per_kg"
    reference_csv: RelPath | None = None
    cop: CopConfig = CopConfig()

    @model_validator(mode="after")
    def _task_in_dataset(self) -> GaitConfig:
        from envs.gait_dataset import BOVI_DIR, read_meta

        meta = read_meta(self.dataset or BOVI_DIR)
        if self.task not in meta.conditions:
            raise ValueError(
                f"gait.task={short_repr(self.task)}: not a condition of gait dataset {meta.name}; "
                f"valid: {', '.join(meta.conditions)}"
            )
        return self


class DynamicsConfig(StrictModel):
    """Everything the ankle simulator needs, in one object."""

    ankle: AnkleConfig = AnkleConfig()
    damper: DamperConfig = DamperConfig()
    servo: ServoConfig = ServoConfig()
    integrator: IntegratorConfig = IntegratorConfig()
    gait: GaitConfig = GaitConfig()


class FeedforwardPoint(StrictModel):
    """From `gait_pct` on (until the next point), the schedule asks for `damper_deg`."""

    gait_pct: float = Field(ge=0.0, lt=100.0)
    damper_deg: float = Field(ge=0.0, le=VALVE_RANGE_DEG)


class FeedforwardConfig(StrictModel):
    """The paper's feedforward damping schedule: adjustment points over the gait cycle (the
    `feedforward` controllers, and the base command of the residual action). The default is
    configs/paper.yaml's schedule, as every default is paper.yaml's value (a test holds them
    equal), so that a partial configuration file means paper.yaml with its own changes."""

    points: list[FeedforwardPoint] = [
        FeedforwardPoint(gait_pct=0.0, damper_deg=67.9),
        FeedforwardPoint(gait_pct=9.33, damper_deg=195.1),
        FeedforwardPoint(gait_pct=24.78, damper_deg=270.0),
        FeedforwardPoint(gait_pct=68.73, damper_deg=114.6),
    ]

    @field_validator("points")
    @classmethod
    def _increasing(cls, points: list[FeedforwardPoint]) -> list[FeedforwardPoint]:
        pct = [p.gait_pct for p in points]
        if not points or any(b <= a for a, b in zip(pct, pct[1:])):
            raise ValueError(f"gait_pct values {pct} must be non-empty and increase")
        return points


class PhaseEstimateConfig(StrictModel):
    """Gait phase from the sensed forces, as the prototype must: a heel strike is the total
    force rising past `heel_strike_N`, timed between control steps (`strike_timing`); the
    stride time is the mean of the last strides."""

    heel_strike_N: float = Field(50.0, gt=0.0)
    initial_stride_time_s: float = Field(1.1, gt=0.2, le=5.0)  # before two strikes are seen
    strides_averaged: int = Field(3, ge=1, le=32)
    min_stride_time_s: float = Field(0.4, gt=0.0)  # shorter intervals are bounces, ignored
    # when the strike happened: where the force crossed the threshold between two steps, or
    # the step that first read it (the first version; up to one control step late)
    strike_timing: Literal["interpolated", "step"] = "interpolated"

    def follow_contact(self, contact_N: float) -> None:
        """`heel_strike_N` is derived from the one foot-loaded setting, sensing.stance.
        contact_N: refused when set apart from it, else written past validation, so that it
        never counts as set (a dumped configuration read back is not "set apart")."""
        if "heel_strike_N" in self.model_fields_set and self.heel_strike_N != contact_N:
            raise ValueError(
                f"controllers.phase_estimate.heel_strike_N={self.heel_strike_N:g}: derived from "
                f"sensing.stance.contact_N ({contact_N:g}), the one foot-loaded setting; set that instead"
            )
        self.__dict__["heel_strike_N"] = contact_N
        self.model_fields_set.discard("heel_strike_N")


class EncoderConfig(StrictModel):
    """How the ankle angle and velocity reach the observation: the encoder's resolution (0:
    the exact angle) and the velocity, exact or estimated from the measured angle as the
    prototype must (first-order low-pass of the finite difference, `envs/encoder.py`)."""

    resolution_deg: float = Field(0.0, ge=0.0, le=10.0)
    velocity: Literal["exact", "estimated"] = "exact"
    velocity_time_constant_s: float = Field(0.02, ge=0.0, le=1.0)  # 0: the bare finite difference


class ObservationConfig(StrictModel):
    """Which terms the policy sees (each is something the prototype can measure) and how the
    plantar forces are sensed: `gaussian` adds the subject's noise, offset and drift to the
    true force; `magnetometer` runs the magnetometer simulator and the force MLP. The terms
    after `time_since_heel_strike` are off by default (bundles trained before stay valid)."""

    forces: bool = True  # sensed rearfoot and forefoot force
    ankle_angle: bool = True
    ankle_velocity: bool = True
    last_command: bool = True
    time_since_heel_strike: bool = True
    gait_phase: bool = False  # sensed gait phase (0..1) and stride period (controllers.phase_estimate)
    reference: bool = False  # reference angle at the sensed phase and the tracking error against it
    # the last whole stride (strike to strike) in three numbers: peak sensed load, and the mean
    # and RMS tracking error over its sensed 10-55 %, which tell the subject's weight and how
    # the damper behaves (scale, latency) before this stride's early stance
    last_stride: bool = False
    history_length: int = Field(1, ge=1, le=32)  # K: the last K observations, newest first
    encoder: EncoderConfig = EncoderConfig()
    force_sensing: Literal["gaussian", "magnetometer"] = "gaussian"
    force_model_dir: RelPath | None = None  # magnetometer: rear/ and fore/ model dirs; None trains one


class RandomisationConfig(StrictModel):
    """Per-episode conditions, each drawn uniformly from [low, high] (low == high: fixed).
    null keeps the value of the gait or servo section (walking speed: the task's own; "all":
    the whole range of the data's speed classes, XS..L; body mass "condition": the mass the
    drawn condition records, a lab subject's own)."""

    body_mass_kg: Range | Literal["condition"] | None = None  # condition: the drawn one's subject's
    walking_speed_m_s: Range | Literal["all"] | None = None
    stride_variability: Range | None = None
    force_noise_N: Range = (5.0, 5.0)  # sensed-force error SD (cf. paper test MAE 3.79 N)
    force_offset_N: Range = (0.0, 0.0)  # constant sensor bias over the episode
    force_drift_N_per_s: Range = (0.0, 0.0)  # bias growing through the episode
    servo_slew_deg_per_s: Range | None = None  # None: the servo section's value
    servo_latency_s: Range | None = None
    damping_scale: Range = (1.0, 1.0)  # true b(phi) / fitted b(phi): the damper fit's error
    # gait dataset conditions, one drawn per episode and walked at its own speed (a scenario
    # set's gait.conditions land here); None: the gait section's task or walking speed
    conditions: list[str] | None = Field(None, min_length=1)

    @model_validator(mode="after")
    def _conditions_or_speed(self) -> RandomisationConfig:
        if self.conditions and self.walking_speed_m_s is not None:
            raise ValueError("conditions walk at their own speeds; remove walking_speed_m_s")
        return self


class RewardConfig(StrictModel):
    """Reward per control step: tracking over stance, minus servo effort, servo travel, the
    correction asked of the schedule (residual mode) and end-stop impacts."""

    tracking_weight_per_deg2: float = Field(0.01, ge=0.0)
    early_mid_stance_weight: float = Field(1.0, ge=0.0)  # 10-55 %: where a damper can act
    other_stance_weight: float = Field(0.1, ge=0.0)
    effort_weight_per_deg: float = Field(0.001, ge=0.0)
    end_stop_penalty: float = Field(1.0, ge=0.0)
    servo_travel_weight_per_deg: float = Field(0.0, ge=0.0)  # per deg the servo actually moved
    # residual mode: per deg of correction asked of the schedule, so a policy leaves the
    # schedule only where that pays (an L1 cost: below its weight, no correction at all)
    residual_weight_per_deg: float = Field(0.0, ge=0.0)


class AuthorityConfig(StrictModel):
    """Earned authority, the residual's guard against doing harm where the schedule fits
    (docs/no-harm.md): the correction a residual action asks for is scaled by
        authority = clip((E - from_error_deg) / (full_error_deg - from_error_deg), 0, 1),
    E the RMS tracking error of the last whole sensed stride over its sensed 10-55 % (the
    measured angle against the reference at the sensed phase: what the prototype knows). A
    wearer the schedule tracks within `from_error_deg` gets the schedule and nothing else; the
    correction earns full weight from `full_error_deg`. Until the second whole stride has been
    seen (the first is phased on the configured initial stride time, not the wearer's) the
    authority is `before_first_stride`."""

    from_error_deg: float = Field(ge=0.0, le=30.0)
    full_error_deg: float = Field(gt=0.0, le=60.0)
    before_first_stride: float = Field(1.0, ge=0.0, le=1.0)

    @model_validator(mode="after")
    def _ordered(self) -> AuthorityConfig:
        if self.full_error_deg <= self.from_error_deg:
            raise ValueError(
                f"full_error_deg={self.full_error_deg:g} must be above from_error_deg={self.from_error_deg:g}"
            )
        return self


class ActionConfig(StrictModel):
    """What the action in [-1, 1] means. `absolute`: the servo angle over its travel.
    `residual`: a correction of up to +-`residual_range_deg` (servo deg) added to the
    feedforward:sensed command (controllers.feedforward on the sensed phase), so action 0 is
    that baseline. From `schedule_alone_from_pct` of the sensed gait cycle to the next heel
    strike the schedule commands alone and the action is ignored (100: never): late in swing
    the foot is off the ground, the damper does not change the tracking, and a policy's
    command there only moves the servo. (The ignored action still counts in the effort term,
    the residual cost and the last-action observation, as any action does.) An optional first-order low-pass
    (`filter_time_constant_s`, 0: off) smooths the servo command in either mode, or in
    residual mode only the correction (`filter_input: residual`): the schedule's own steps then
    reach the servo unsmoothed, so the action 0 is the baseline exactly, filter or not."""

    mode: Literal["absolute", "residual"] = "absolute"
    residual_range_deg: float = Field(30.0, gt=0.0, le=180.0)
    schedule_alone_from_pct: float = Field(100.0, gt=0.0, le=100.0)
    filter_time_constant_s: float = Field(0.0, ge=0.0, le=1.0)
    filter_input: Literal["command", "residual"] = "command"
    authority: AuthorityConfig | None = None

    @model_validator(mode="after")
    def _residual_filter_needs_residual_mode(self) -> ActionConfig:
        if self.filter_input == "residual" and self.mode != "residual":
            raise ValueError(
                f"filter_input='residual' filters the correction over the schedule, so it needs "
                f"mode='residual' (got mode={self.mode!r}); use filter_input='command'"
            )
        if self.authority is not None and self.mode != "residual":
            raise ValueError(
                f"authority scales the correction over the schedule, so it needs mode='residual' "
                f"(got mode={self.mode!r})"
            )
        if self.authority is not None and self.filter_time_constant_s > 0 and self.filter_input != "residual":
            raise ValueError(
                "authority with a command filter: without authority the command would be the "
                "schedule lagged by the filter, not the schedule; use filter_input='residual'"
            )
        return self

    @property
    def reads_schedule(self) -> bool:
        """Whether a command reads the schedule at the sensed phase (residual mode, or a
        schedule-alone window): the phase must then be tracked and the schedule given."""
        return self.mode == "residual" or self.schedule_alone_from_pct < 100.0


class MixtureComponent(StrictModel):
    """Other conditions that an episode draws its subject from with `probability` instead of
    `env.randomisation`: e.g. the paper's operating point, which wide ranges meet only at a
    corner (stride variability 0 is the edge of [0, 1])."""

    probability: float = Field(gt=0.0, lt=1.0)
    randomisation: RandomisationConfig


# The modes a walk can hold (envs/walks.py says where each one's strides come from).
WalkMode = Literal[
    "level", "ramp_ascent", "ramp_descent", "stairs_ascent", "stairs_descent", "stand",
    "toe_walking", "heel_walking",
]


class WalkSegment(StrictModel):
    """One segment of a walk: a mode for some strides (standing: for some seconds), level
    walking at a speed (None: the subject's own pace)."""

    mode: WalkMode
    speed_m_s: float | None = Field(None, gt=0.0, le=5.0)
    strides: int | None = Field(None, ge=1, le=1000)
    seconds: float | None = Field(None, gt=0.0, le=60.0)

    @model_validator(mode="after")
    def _one_length(self) -> WalkSegment:
        if self.strides is None and self.seconds is None:
            unit = "seconds: 3" if self.mode == "stand" else "strides: 4"
            raise ValueError(f"mode={self.mode}: the segment has no length; give {unit}")
        if self.mode == "stand":
            if self.seconds is None or self.strides is not None:
                raise ValueError(f"mode=stand: a standing segment lasts seconds (seconds: 3), not strides "
                                 f"(got strides={self.strides}, seconds={self.seconds})")
        elif self.strides is None or self.seconds is not None:
            raise ValueError(f"mode={self.mode}: a walking segment lasts strides (strides: 4), not seconds "
                             f"(got strides={self.strides}, seconds={self.seconds})")
        if self.speed_m_s is not None and self.mode != "level":
            raise ValueError(f"speed_m_s={self.speed_m_s}: only level walking takes a speed; "
                             f"{self.mode} walks at its data's own pace")
        return self


class WalkChain(StrictModel):
    """A random walk: a Markov chain over modes. From `start`, each segment lasts a number of
    strides drawn from `dwell_strides[mode]` (standing: `stand_seconds`), then the next mode is
    drawn with the weights `next[mode]` (level to level: a change of speed, each level segment
    at a speed drawn from `level_speed_m_s`), until the walk holds `strides` strides (transition
    strides and a standing segment count one each)."""

    strides: int = Field(40, ge=1, le=1000)
    start: WalkMode = "level"
    next: dict[WalkMode, dict[WalkMode, float]]
    dwell_strides: dict[WalkMode, tuple[int, int]] = {}
    stand_seconds: Range = (1.0, 4.0)
    level_speed_m_s: Range = (0.9, 1.8)

    @model_validator(mode="after")
    def _closed(self) -> WalkChain:
        for mode, weights in self.next.items():
            bad = {k: w for k, w in weights.items() if not w > 0.0}
            if not weights or bad:
                raise ValueError(f"next.{mode}={short_repr(weights)}: give at least one weight, each > 0")
        reached = {self.start} | {m for w in self.next.values() for m in w}
        stuck = sorted(m for m in reached if m not in self.next)
        if stuck:
            raise ValueError(f"next: modes {stuck} are reached but have no next modes; give next.{stuck[0]}")
        undwelt = sorted(m for m in reached if m != "stand" and m not in self.dwell_strides)
        if undwelt:
            raise ValueError(f"dwell_strides: modes {undwelt} have no [fewest, most] strides")
        for mode, (lo, hi) in self.dwell_strides.items():
            if not 1 <= lo <= hi:
                raise ValueError(f"dwell_strides.{mode}=[{lo}, {hi}]: need 1 <= fewest <= most")
        return self


class WalkConfig(StrictModel):
    """A walk per episode: the same `segments` for every subject, or a new walk drawn from
    `chain` for each."""

    segments: list[WalkSegment] | None = Field(None, min_length=1)
    chain: WalkChain | None = None

    @model_validator(mode="after")
    def _one_kind(self) -> WalkConfig:
        from envs.walks import check_chain, check_segments

        if (self.segments is None) == (self.chain is None):
            raise ValueError("walk: give either segments (a fixed walk) or chain (random walks), one of them")
        if self.segments is not None:
            check_segments(self.segments)
        else:
            check_chain(self.chain)
        return self


class EnvConfig(StrictModel):
    """The Gymnasium environment: episode length, observation, reward, randomisation (and the
    components mixed into it, drawn first when there are any)."""

    strides_per_episode: int = Field(3, ge=1)
    observation: ObservationConfig = ObservationConfig()
    action: ActionConfig = ActionConfig()
    reward: RewardConfig = RewardConfig()
    randomisation: RandomisationConfig = RandomisationConfig()
    randomisation_mixture: list[MixtureComponent] = []
    walk: WalkConfig | None = None  # episodes are walks (envs/walks.py), as long as the walk

    @model_validator(mode="after")
    def _residual_cost_needs_residual_actions(self) -> EnvConfig:
        if self.reward.residual_weight_per_deg > 0.0 and self.action.mode != "residual":
            raise ValueError(
                f"reward.residual_weight_per_deg={self.reward.residual_weight_per_deg:g}: a cost "
                "of the correction to the schedule needs action.mode=residual"
            )
        return self

    @model_validator(mode="after")
    def _mixture_leaves_room(self) -> EnvConfig:
        total = sum(c.probability for c in self.randomisation_mixture)
        if total >= 1.0:
            raise ValueError(
                f"randomisation_mixture: probabilities sum to {total:g}; they must leave "
                "env.randomisation a share (sum < 1)"
            )
        return self
