"""Physically based simulator of the plantar sensing modules (magnets in a lattice over five
three-axis MLX90393 magnetometers), producing the raw channels the force estimator reads.

Per module: five axially magnetised magnets sit in the lattice `magnet_height_mm` above five
magnetometers laid out as a cross (centre + four at `sensor_pitch_mm`). A normal load F
compresses the lattice by d(F) from F = k d (1 + (d / d_s)^2), inverted by table; the magnets
nearer the load move more (a smooth load-distribution factor per magnet), and a tangential
load shears them sideways. Each magnetometer measures the summed point-dipole field
B = mu0 / (4 pi) (3 (m.r) r / |r|^5 - m / |r|^3) of all magnets (and, with cross-talk, of the
other module's), then the read-out adds the chip's effects: temperature scaling of the magnets'
remanence along a temperature sine (amplitude and period settable), a per-session offset, a
steady drift and a random-walk drift per channel, white noise, quantisation to the LSB and
saturation at full scale. Before the lattices, optional load perturbations
(`LoadPerturbationConfig`, off by default) add white noise to each loaded module's load, carry a
share of it to the other module, and add a tangential load (fore-aft shear, off-axis).
Loading/unloading hysteresis comes from a rate-independent state
z in [-1, 1] (Bouc-Wen-like) that makes the lattice lag on unloading; creep adds a compression
c that follows `creep_fraction` of the elastic one with time constant `creep_tau_s`, under load
and back (so the lattice is still recovering early in swing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sensing.sensing_config import (
    FootSensingConfig,
    LatticeConfig,
    LoadPerturbationConfig,
    MagnetometerConfig,
)

MU0_OVER_4PI = 1e-7
N_SENSORS = 5
CHANNELS_PER_MODULE = 3 * N_SENSORS
CHANNEL_NAMES = [f"m{i + 1}_{axis}_uT" for i in range(N_SENSORS) for axis in "xyz"]
# How strongly each magnet follows the mean compression (load spreads from the centre).
LOAD_SHARE = np.array([1.15, 0.95, 0.92, 1.03, 0.95])


def sensor_layout_m(pitch_mm: float) -> np.ndarray:
    """(5, 3) magnetometer positions: centre then +x, -x, +y, -y."""
    p = pitch_mm * 1e-3
    return np.array([[0, 0, 0], [p, 0, 0], [-p, 0, 0], [0, p, 0], [0, -p, 0]], dtype=float)


def dipole_field_T(sensors_m: np.ndarray, magnets_m: np.ndarray, moment_A_m2: float) -> np.ndarray:
    """Summed field (T) at each sensor of z-magnetised point dipoles.

    sensors_m: (..., S, 3); magnets_m: (..., M, 3) with matching leading dims. Returns (..., S, 3).
    """
    r = sensors_m[..., :, None, :] - magnets_m[..., None, :, :]
    dist = np.linalg.norm(r, axis=-1, keepdims=True)
    m = np.array([0.0, 0.0, moment_A_m2])
    m_dot_r = r[..., 2:3] * moment_A_m2
    field = MU0_OVER_4PI * (3.0 * m_dot_r * r / dist**5 - m / dist**3)
    return field.sum(axis=-2)


class Lattice:
    """Force-displacement of the lattice with its unit-cell stiffness scaling and hysteresis."""

    def __init__(self, cfg: LatticeConfig) -> None:
        self.cfg = cfg
        self.stiffness_N_per_mm = cfg.stiffness_N_per_mm_at_4_75 * (4.75 / cfg.cell_size_mm) ** 3
        self._d_mm = np.linspace(0.0, 0.9 * cfg.magnet_height_mm, 2000)
        self._f_N = self.force_N(self._d_mm)

    def force_N(self, compression_mm: np.ndarray) -> np.ndarray:
        d = np.asarray(compression_mm, dtype=float)
        return self.stiffness_N_per_mm * d * (1.0 + (d / self.cfg.stiffening_mm) ** 2)

    def compression_mm(self, force_N: np.ndarray) -> np.ndarray:
        """Elastic compression for a normal force (no hysteresis); compressive force >= 0."""
        return np.interp(np.maximum(force_N, 0.0), self._f_N, self._d_mm)

    def compression_with_hysteresis_mm(
        self, force_N: np.ndarray, dt_s: float | None = None, state: LatticeState | None = None
    ) -> np.ndarray:
        """Compression along a force history: on unloading the lattice lags (larger d); with
        the sample interval `dt_s`, creep follows (see module doc). `state` carries the
        hysteresis and creep states from one call to the next (a session read in parts)."""
        f = np.maximum(np.asarray(force_N, dtype=float), 0.0)
        state = state or LatticeState()
        z = np.empty_like(f)
        previous = f[0] if state.last_force_N is None else state.last_force_N
        df = np.diff(f, prepend=previous)
        zk = state.z
        for k, step in enumerate(df):  # dz/dF = (1 - z sign(dF)) / F_h: saturates at +/-1
            zk += step / self.cfg.hysteresis_force_N * (1.0 - zk * np.sign(step))
            zk = min(max(zk, -1.0), 1.0)
            z[k] = zk
        state.z, state.last_force_N = zk, float(f[-1]) if f.size else state.last_force_N
        lag = 1.0 + self.cfg.hysteresis_fraction * 0.5 * (1.0 - z)
        d = self.compression_mm(f) * lag
        if dt_s is None or self.cfg.creep_fraction == 0.0:
            return d
        a = dt_s / (self.cfg.creep_tau_s + dt_s)
        creep = np.empty_like(d)
        c = state.creep_mm
        for k, target in enumerate(self.cfg.creep_fraction * d):
            c += a * (target - c)
            creep[k] = c
        state.creep_mm = c
        return d + creep


@dataclass
class LatticeState:
    """What a lattice remembers between samples: hysteresis state, creep, the last force."""

    z: float = 1.0
    creep_mm: float = 0.0
    last_force_N: float | None = None


class SensingModule:
    """One module: lattice, magnets and five magnetometers (see module docstring)."""

    def __init__(self, lattice: LatticeConfig, origin_mm: tuple[float, float] = (0.0, 0.0)) -> None:
        self.lattice = Lattice(lattice)
        self.cfg = lattice
        offset = np.array([origin_mm[0], origin_mm[1], 0.0]) * 1e-3
        self.sensors_m = sensor_layout_m(lattice.sensor_pitch_mm) + offset
        # Magnets sit above the sensors, shifted 1.5 mm outward so x/y fields are not zero.
        rest = self.sensors_m.copy()
        rest[:, :2] += 0.15 * (self.sensors_m[:, :2] - offset[:2])
        rest[0, :2] += np.array([0.8e-3, 0.5e-3])
        rest[:, 2] = lattice.magnet_height_mm * 1e-3
        self.magnets_rest_m = rest

    def magnet_positions_m(self, compression_mm: np.ndarray, shear_N: np.ndarray | None = None) -> np.ndarray:
        """(T, 5, 3) magnet positions for compressions (T,) and optional tangential loads (T, 2)."""
        d = np.asarray(compression_mm, dtype=float)[:, None] * LOAD_SHARE[None, :] * 1e-3
        pos = np.repeat(self.magnets_rest_m[None], d.shape[0], axis=0)
        pos[..., 2] -= d
        if shear_N is not None:
            pos[..., :2] += (np.asarray(shear_N)[:, None, :] * self.cfg.shear_compliance_mm_per_N) * 1e-3
        return pos


# Fore-aft direction of the shear under each module (rearfoot brakes, forefoot propels).
SHEAR_AP_SIGN = np.array([-1.0, 1.0])


def perturbed_loads(
    forces_N: np.ndarray, shear_N: np.ndarray | None, p: LoadPerturbationConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray | None]:
    """The normal loads (T, n_modules) and tangential loads (T, n_modules, 2) the lattices feel
    under the perturbations; with every perturbation off, the inputs themselves (and `rng`
    draws nothing), so a default session reads as it always did."""
    forces = forces_N
    n_mod = forces.shape[1]
    if p.module_cross_talk_fraction and n_mod == 2:
        c = p.module_cross_talk_fraction
        forces = (1.0 - c) * forces + c * forces[:, ::-1]
    if p.force_noise_N:  # only under load: a module off the ground (a tare's rest) feels none
        forces = forces + rng.normal(0.0, p.force_noise_N, forces.shape) * (forces > 0.0)
    if p.shear_ap_N_per_N or p.shear_ml_N_per_N:
        normal = np.maximum(forces, 0.0)
        added = np.stack(
            [p.shear_ap_N_per_N * SHEAR_AP_SIGN[:n_mod] * normal, p.shear_ml_N_per_N * normal], axis=-1
        )
        shear_N = added if shear_N is None else np.asarray(shear_N, dtype=float) + added
    return forces, shear_N


class FootSensor:
    """Two modules (rearfoot, forefoot) with their magnetometer read-out: 30 channels in uT."""

    def __init__(self, cfg: FootSensingConfig) -> None:
        self.cfg = cfg
        self.modules = [
            SensingModule(cfg.lattice, (0.0, 0.0)),
            SensingModule(cfg.lattice, (cfg.module_spacing_mm, 0.0)),
        ]

    def true_field_uT(
        self,
        forces_N: np.ndarray,
        shear_N: np.ndarray | None = None,
        hysteresis: bool = True,
        dt_s: float | None = None,
        states: list[LatticeState] | None = None,
    ) -> np.ndarray:
        """Noise-free field (T, n_modules * 15) for normal forces (T, n_modules); `dt_s` (the
        sample interval) turns creep on, `states` (one per module) carry the lattices' memory."""
        forces = np.atleast_2d(np.asarray(forces_N, dtype=float))
        n_mod = forces.shape[1]
        magnets = []
        for k in range(n_mod):
            lat = self.modules[k].lattice
            d = (
                lat.compression_with_hysteresis_mm(forces[:, k], dt_s, None if states is None else states[k])
                if hysteresis
                else lat.compression_mm(forces[:, k])
            )
            magnets.append(self.modules[k].magnet_positions_m(d, None if shear_N is None else shear_N[:, k]))
        channels = []
        for k in range(n_mod):
            sensors = np.broadcast_to(self.modules[k].sensors_m, (forces.shape[0], N_SENSORS, 3))
            sources = magnets if self.cfg.cross_talk else [magnets[k]]
            field = sum(dipole_field_T(sensors, mag, self.cfg.lattice.magnet_moment_A_m2) for mag in sources)
            channels.append(field.reshape(forces.shape[0], CHANNELS_PER_MODULE))
        return np.concatenate(channels, axis=1) * 1e6

    def read(
        self,
        forces_N: np.ndarray,
        sample_rate_hz: float,
        rng: np.random.Generator,
        shear_N: np.ndarray | None = None,
        temperature_degC: np.ndarray | None = None,
    ) -> np.ndarray:
        """What the chips report for a force history, one whole session: (T, n_modules * 15)
        uT, quantised."""
        forces = np.asarray(forces_N, dtype=float)
        forces = forces[:, None] if forces.ndim == 1 else forces
        session = SensorSession(self, sample_rate_hz, rng, forces.shape[1])
        return session.read(forces, shear_N, temperature_degC)


class SensorSession:
    """One sensor session read in parts (stride by stride in the environment): the offsets,
    the temperature path, the drift and the lattices' hysteresis and creep carry on from one
    read to the next, so a walk is one session whatever the pieces."""

    def __init__(
        self, sensor: FootSensor, sample_rate_hz: float, rng: np.random.Generator, n_modules: int = 2
    ) -> None:
        m: MagnetometerConfig = sensor.cfg.magnetometer
        self.sensor, self.rate_hz, self.rng = sensor, sample_rate_hz, rng
        n_ch = n_modules * CHANNELS_PER_MODULE
        self.temperature_phase = rng.uniform(0, 2 * np.pi)
        self.offset_uT = rng.normal(0.0, m.session_offset_uT, n_ch)
        self.drift_rate_uT_per_s = (
            rng.normal(0.0, m.drift_uT_per_s, n_ch) if m.drift_uT_per_s else np.zeros(n_ch)
        )
        self.drift_uT = np.zeros(n_ch)  # the random walk's present value
        self.samples = 0
        self.states = [LatticeState() for _ in range(n_modules)]
        self.lsb_uT = np.tile([m.lsb_xy_uT, m.lsb_xy_uT, m.lsb_z_uT], n_modules * N_SENSORS)
        self.noise_sd_uT = np.tile([m.noise_xy_uT, m.noise_xy_uT, m.noise_z_uT], n_modules * N_SENSORS)

    def temperature_degC(self, n: int) -> np.ndarray:
        """The session's temperature over its next n samples (a sine around 25 degC)."""
        m = self.sensor.cfg.magnetometer
        t_s = (self.samples + np.arange(n)) / self.rate_hz
        return 25.0 + m.temperature_swing_degC * np.sin(
            2 * np.pi * t_s / m.temperature_period_s + self.temperature_phase
        )

    def read(
        self,
        forces_N: np.ndarray,
        shear_N: np.ndarray | None = None,
        temperature_degC: np.ndarray | None = None,
    ) -> np.ndarray:
        """The next samples of the session for forces (T, n_modules): (T, n_modules * 15) uT."""
        m: MagnetometerConfig = self.sensor.cfg.magnetometer
        rng = self.rng
        forces, shear = perturbed_loads(
            np.atleast_2d(np.asarray(forces_N, dtype=float)), shear_N, self.sensor.cfg.perturbation, rng
        )
        field = self.sensor.true_field_uT(forces, shear, dt_s=1.0 / self.rate_hz, states=self.states)
        t, n_ch = field.shape
        if temperature_degC is None:
            temperature_degC = self.temperature_degC(t)
        field *= 1.0 + m.temperature_coeff_per_degC * (np.asarray(temperature_degC)[:, None] - 25.0)
        steps = rng.normal(0.0, m.drift_uT_per_sqrt_s / np.sqrt(self.rate_hz), (t, n_ch))
        drift = self.drift_uT + np.cumsum(steps, axis=0)
        self.drift_uT = drift[-1].copy() if t else self.drift_uT
        if m.drift_uT_per_s:
            drift += np.outer((self.samples + np.arange(t)) / self.rate_hz, self.drift_rate_uT_per_s)
        self.samples += t
        raw = field + self.offset_uT + drift + rng.normal(0.0, 1.0, (t, n_ch)) * self.noise_sd_uT
        return np.clip(np.round(raw / self.lsb_uT) * self.lsb_uT, -m.full_scale_uT, m.full_scale_uT)


def max_field_step_uT(
    cfg: FootSensingConfig, loading_rate_N_per_s: float, frame_rate_hz: float
) -> np.ndarray:
    """The largest change of each of the 30 channels from one frame to the next (uT) a working
    foot can make: each module's force ramped (alone and both together) at the fastest loading
    rate, sampled at the frame rate, through the whole range the chips can read (until a
    channel reaches full scale), under the dipole and lattice model; plus the read-out's noise
    (6 SD of a difference of two reads) and two steps of the quantiser, the model's share with
    a quarter's margin (hysteresis, a foot not quite the model). A change larger than this
    between consecutive frames is corruption, not the foot (hardware/anyskin.py)."""
    m = cfg.magnetometer
    foot = FootSensor(cfg.unperturbed())
    step_N = loading_rate_N_per_s / frame_rate_hz
    forces = np.arange(0.0, 20_000.0, min(step_N, 20.0))  # a fine grid to find the readable range
    readable = np.abs(foot.true_field_uT(np.column_stack([forces, forces]), hysteresis=False)).max(axis=1)
    top_N = forces[max(int(np.searchsorted(readable, m.full_scale_uT)), 1)]
    ramp = np.append(np.arange(0.0, top_N, step_N), top_N)
    zero = np.zeros_like(ramp)
    largest = np.zeros(2 * CHANNELS_PER_MODULE)
    for loads in ((ramp, zero), (zero, ramp), (ramp, ramp)):
        field = foot.true_field_uT(np.column_stack(loads), hysteresis=False)
        field = np.clip(field, -m.full_scale_uT, m.full_scale_uT)
        largest = np.maximum(largest, np.abs(np.diff(field, axis=0)).max(axis=0))
    lsb = np.tile([m.lsb_xy_uT, m.lsb_xy_uT, m.lsb_z_uT], 2 * N_SENSORS)
    noise = np.tile([m.noise_xy_uT, m.noise_xy_uT, m.noise_z_uT], 2 * N_SENSORS)
    return 1.25 * largest + 6.0 * np.sqrt(2.0) * noise + 2.0 * lsb
