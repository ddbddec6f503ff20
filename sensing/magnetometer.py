"""Physically based simulator of the plantar sensing modules (magnets in a lattice over five
three-axis MLX90393 magnetometers), producing the raw channels the force estimator reads.

Per module: five axially magnetised magnets sit in the lattice `magnet_height_mm` above five
magnetometers laid out as a cross (centre + four at `sensor_pitch_mm`). A normal load F
compresses the lattice by d(F) from F = k d (1 + (d / d_s)^2), inverted by table; the magnets
nearer the load move more (a smooth load-distribution factor per magnet), and a tangential
load shears them sideways. Each magnetometer measures the summed point-dipole field
B = mu0 / (4 pi) (3 (m.r) r / |r|^5 - m / |r|^3) of all magnets (and, with cross-talk, of the
other module's), then the read-out adds the chip's effects: temperature scaling of the magnets'
remanence, a per-session offset, slow random-walk drift, white noise, quantisation to the LSB
and saturation at full scale. Loading/unloading hysteresis comes from a rate-independent state
z in [-1, 1] (Bouc-Wen-like) that makes the lattice lag on unloading.
"""

from __future__ import annotations

import numpy as np

from sensing.config import FootSensingConfig, LatticeConfig, MagnetometerConfig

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

    def compression_with_hysteresis_mm(self, force_N: np.ndarray) -> np.ndarray:
        """Compression along a force history: on unloading the lattice lags (larger d)."""
        f = np.maximum(np.asarray(force_N, dtype=float), 0.0)
        z = np.empty_like(f)
        state = 1.0
        df = np.diff(f, prepend=f[0])
        for k, step in enumerate(df):  # dz/dF = (1 - z sign(dF)) / F_h: saturates at +/-1
            state += step / self.cfg.hysteresis_force_N * (1.0 - state * np.sign(step))
            state = min(max(state, -1.0), 1.0)
            z[k] = state
        lag = 1.0 + self.cfg.hysteresis_fraction * 0.5 * (1.0 - z)
        return self.compression_mm(f) * lag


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


class FootSensor:
    """Two modules (rearfoot, forefoot) with their magnetometer read-out: 30 channels in uT."""

    def __init__(self, cfg: FootSensingConfig) -> None:
        self.cfg = cfg
        self.modules = [
            SensingModule(cfg.lattice, (0.0, 0.0)),
            SensingModule(cfg.lattice, (cfg.module_spacing_mm, 0.0)),
        ]

    def true_field_uT(
        self, forces_N: np.ndarray, shear_N: np.ndarray | None = None, hysteresis: bool = True
    ) -> np.ndarray:
        """Noise-free field (T, n_modules * 15) for normal forces (T, n_modules)."""
        forces = np.atleast_2d(np.asarray(forces_N, dtype=float))
        n_mod = forces.shape[1]
        magnets = []
        for k in range(n_mod):
            lat = self.modules[k].lattice
            d = (
                lat.compression_with_hysteresis_mm(forces[:, k])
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
        """What the chips report for a force history: (T, n_modules * 15) uT, quantised."""
        m: MagnetometerConfig = self.cfg.magnetometer
        field = self.true_field_uT(forces_N, shear_N)
        t, n_ch = field.shape
        if temperature_degC is None:
            phase = rng.uniform(0, 2 * np.pi)
            temperature_degC = 25.0 + m.temperature_swing_degC * np.sin(
                2 * np.pi * np.arange(t) / max(t, 1) + phase
            )
        field = field * (1.0 + m.temperature_coeff_per_degC * (np.asarray(temperature_degC)[:, None] - 25.0))
        offset = rng.normal(0.0, m.session_offset_uT, n_ch)
        drift = np.cumsum(rng.normal(0.0, m.drift_uT_per_sqrt_s / np.sqrt(sample_rate_hz), (t, n_ch)), axis=0)
        lsb = np.tile([m.lsb_xy_uT, m.lsb_xy_uT, m.lsb_z_uT], n_ch // 3)
        noise_sd = np.tile([m.noise_xy_uT, m.noise_xy_uT, m.noise_z_uT], n_ch // 3)
        raw = field + offset + drift + rng.normal(0.0, 1.0, (t, n_ch)) * noise_sd
        return np.clip(np.round(raw / lsb) * lsb, -m.full_scale_uT, m.full_scale_uT)
