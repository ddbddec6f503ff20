"""Typed configuration of the sensing stack (on the shared base, `configs.schema.StrictModel`)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from configs.schema import StrictModel


class MagnetometerConfig(StrictModel):
    """MLX90393 read-out. Defaults follow the eFlesh recordings: 2.4 uT (x, y) and 3.872 uT (z)
    steps; the chip saturates at +/-50 mT whatever the gain (datasheet's maximum field)."""

    lsb_xy_uT: float = Field(2.4, gt=0.0)
    lsb_z_uT: float = Field(3.872, gt=0.0)
    full_scale_uT: float = Field(50_000.0, gt=0.0)
    noise_xy_uT: float = Field(3.0, ge=0.0)  # eFlesh rest noise 3-13 uT per channel
    noise_z_uT: float = Field(6.0, ge=0.0)
    drift_uT_per_sqrt_s: float = Field(0.5, ge=0.0)  # slow random-walk baseline drift
    drift_uT_per_s: float = Field(0.0, ge=0.0)  # steady drift (magnets settling), SD over channels
    session_offset_uT: float = Field(20.0, ge=0.0)  # baseline shift between sessions (SD)
    temperature_coeff_per_degC: float = Field(-0.0012, le=0.0, ge=-0.01)  # NdFeB Br
    temperature_swing_degC: float = Field(2.0, ge=0.0)  # amplitude of a sine around 25 degC
    temperature_period_s: float = Field(300.0, gt=0.0)  # a slow swing over a walk


class LatticeConfig(StrictModel):
    """BCC lattice under the magnets: force-displacement F = k d (1 + (d / d_stiff)^2), with k
    scaling as (4.75 mm / cell)^3 (smaller cells are stiffer, paper Fig. 4a), loading/unloading
    hysteresis and the magnet layout over five magnetometers."""

    cell_size_mm: Literal[4.0, 4.5, 4.75] = 4.75
    stiffness_N_per_mm_at_4_75: float = Field(120.0, gt=0.0)
    stiffening_mm: float = Field(3.0, gt=0.0)
    hysteresis_fraction: float = Field(0.04, ge=0.0, le=0.5)
    hysteresis_force_N: float = Field(40.0, gt=0.0)
    magnet_height_mm: float = Field(7.0, gt=0.0)
    magnet_moment_A_m2: float = Field(0.009, gt=0.0)
    sensor_pitch_mm: float = Field(9.0, gt=0.0)
    shear_compliance_mm_per_N: float = Field(0.002, ge=0.0)
    creep_fraction: float = Field(0.0, ge=0.0, le=0.5)  # extra compression under sustained load
    creep_tau_s: float = Field(2.0, gt=0.0)  # time constant of creep and of its recovery


class LoadPerturbationConfig(StrictModel):
    """What reaches the lattices besides the two module forces a stride prescribes: the
    sensing benchmark's perturbations (docs/gait-events.md), all off by default. The force
    models are trained without them (they are what a model has not seen). Field drift is the
    magnetometer's own setting (`magnetometer.drift_uT_per_s`)."""

    force_noise_N: float = Field(0.0, ge=0.0, le=500.0)  # white noise on a loaded module's load, SD
    # share of each module's load the plate carries over to the other module's lattice (the
    # total is kept); the magnetic cross-talk between the modules is `cross_talk`
    module_cross_talk_fraction: float = Field(0.0, ge=0.0, le=0.5)
    # tangential load per N of normal load along the foot: braking (-x) under the rearfoot,
    # propulsion (+x) under the forefoot, as the ground reaction's fore-aft component in stance
    shear_ap_N_per_N: float = Field(0.0, ge=0.0, le=1.0)
    # off-axis (mediolateral) load per N of normal load, one direction under both modules
    shear_ml_N_per_N: float = Field(0.0, ge=-1.0, le=1.0)


class FootSensingConfig(StrictModel):
    """Two modules (rearfoot, forefoot), the magnetic cross-talk between them, and the load
    perturbations the benchmark adds (off by default)."""

    magnetometer: MagnetometerConfig = MagnetometerConfig()
    lattice: LatticeConfig = LatticeConfig()
    module_spacing_mm: float = Field(110.0, gt=20.0)
    cross_talk: bool = True
    perturbation: LoadPerturbationConfig = LoadPerturbationConfig()

    def unperturbed(self) -> FootSensingConfig:
        """This foot without the load perturbations: what the force models are trained on."""
        return self.model_copy(update={"perturbation": LoadPerturbationConfig()})


MAX_HISTORY = 8  # the longest history window: previous frames a dataset keeps per sample


class ForceModelRecipe(StrictModel):
    """The force MLP's training recipe; the default is the paper's, exactly. `history` k > 0
    stacks the k frames before each one as inputs (a causal window over the frame stream, each
    relative to the reference when tared), so a model can absorb labels that lag the field."""

    hidden: list[int] = [64, 32]
    epochs: int = Field(200, ge=1)
    learning_rate: float = Field(1e-3, gt=0.0)
    batch_size: int = Field(64, ge=1)  # not in the paper: a common Adam default
    split: tuple[float, float, float] = (0.70, 0.15, 0.15)
    tare: bool = False  # option: inputs relative to each session's unloaded reference field
    unloaded_max: float = Field(0.0, ge=0.0)  # tare: labels <= this (data's unit) are unloaded
    history: int = Field(0, ge=0, le=MAX_HISTORY)  # previous frames stacked as inputs
    scale_output: bool = False  # train on force / training peak (O(1) targets), exported in the unit
    seed: int = 0


# Named recipes (`ankle sensing train/loso --recipe NAME`, `sensing.recipes`): "paper" is the
# default recipe; "cross-session" is the recipe for a new session, chosen by the validation
# RMSE inside the training session (never the held-out one) among those whose pipeline costs
# <= 20 us a frame (docs/sensing-cross-session.md): tared, targets scaled, 64-32 (the paper's
# widths), 1600 epochs, a 90/5/5 split and a causal window of 5 frames (t, t-1, ..., t-4).
NAMED_RECIPES: dict[str, ForceModelRecipe] = {
    "paper": ForceModelRecipe(),
    "cross-session": ForceModelRecipe(
        hidden=[64, 32], epochs=1600, split=(0.90, 0.05, 0.05), tare=True, history=4, scale_output=True
    ),
}


class TareConfig(StrictModel):
    """The unloaded reference field the force models read relative to (sensing/tare.py): a tare
    over a rest at start-up, then re-zeroing whenever the stance classifier has said no-contact
    for `settle_s`: the reference follows the field through a first-order low-pass of time
    constant `tau_s`, which cancels offset drift and temperature stride by stride."""

    tare_s: float = Field(2.0, ge=0.0)  # start-up rest the tare averages (0: no tare)
    rezero: bool = True
    settle_s: float = Field(0.15, ge=0.0)  # skip the lattice's recovery right after unloading
    tau_s: float = Field(0.5, gt=0.0)
    # swing read against the walk itself, so an offset that lifts the swing reading above the
    # contact threshold cannot lock re-zeroing out: the total force within `swing_band_N` of
    # its minimum over the last `swing_window_s`, while that window spans at least
    # `walking_range_N` (a stride, not a foot standing still); 0 N: the classifier alone.
    # Off by default: a user standing and shifting weight by more than `walking_range_N`
    # holds a light load near the window's minimum, and the gate would re-zero it away
    # (80 N suits the simulated walk, whose swing reading varies by tens of N)
    swing_band_N: float = Field(0.0, ge=0.0)
    swing_window_s: float = Field(2.0, gt=0.0, le=10.0)  # longer than the slowest stride
    walking_range_N: float = Field(300.0, gt=0.0)
    max_rest_sd_uT: float = Field(40.0, gt=0.0)  # tare: a channel moving more is not at rest
    # tare: a rest reading more than this (either module, against the training rest field) is a
    # loaded foot; session offsets alone read up to ~40 N in simulation, a standing user >300 N
    max_rest_force_N: float = Field(150.0, gt=0.0)
    # temperature correction, when frames carry the chips' temperature: the field's change from
    # the reference is divided by 1 + coeff (T - ref) (the magnets' remanence; 0 turns it off)
    temperature_coeff_per_degC: float = Field(-0.0012, le=0.0, ge=-0.01)
    temperature_ref_degC: float = Field(25.0, ge=-40.0, le=125.0)


class StanceConfig(StrictModel):
    """Rule-based stance classifier on the forefoot share of the total plantar force.
    `contact_N` is the project's one "foot loaded" setting: the total force at or above which
    the foot is loaded, for the classifier, the sensed gait phase and the observation."""

    contact_N: float = Field(50.0, ge=0.0)
    heel_strike_max_fore_share: float = Field(0.15, ge=0.0, le=1.0)
    foot_flat_max_fore_share: float = Field(0.50, ge=0.0, le=1.0)
    dorsiflexion_max_fore_share: float = Field(0.85, ge=0.0, le=1.0)
    debounce_samples: int = Field(1, ge=1)

    @model_validator(mode="after")
    def _ordered(self) -> StanceConfig:
        edges = [
            self.heel_strike_max_fore_share,
            self.foot_flat_max_fore_share,
            self.dorsiflexion_max_fore_share,
        ]
        if any(b <= a for a, b in zip(edges, edges[1:])):
            raise ValueError(f"sensing.stance: fore-share thresholds {edges} must increase")
        return self
