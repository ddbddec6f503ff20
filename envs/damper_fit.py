"""Damper characterisation from bench data, following the paper's procedure (section II-D).

Input: a CSV of compression tests with columns adjustment_deg, displacement_m, velocity_m_s,
force_N. Rows with |velocity| below `quasi_static_m_s` are the low-speed quasi-static test:
force = k_r x + F0 gives the spring stiffness and preload by least squares. For every other
adjustment angle, the elastic and preload parts are subtracted and b = F_damping / velocity is
fitted through the origin (compression strokes only: the damper is one-way). Finally
b(phi) = A exp(k phi) + c is fitted to the per-angle b with R^2 reported.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import curve_fit

from envs.damper import damping_law_Ns_per_m
from envs.env_config import VALVE_RANGE_DEG
from sensing.tables import read_numeric_csv

COLUMNS = ["adjustment_deg", "displacement_m", "velocity_m_s", "force_N"]


@dataclass(frozen=True)
class DamperFit:
    """The fitted spring, preload and damping law, with the per-angle damping it was fitted to."""

    spring_k_N_per_m: float
    preload_N: float
    angles_deg: np.ndarray
    damping_Ns_per_m: np.ndarray
    fit_A_Ns_per_m: float
    fit_k_per_deg: float
    fit_c_Ns_per_m: float
    r_squared: float

    def model(self, phi_deg: np.ndarray) -> np.ndarray:
        """The fitted law b(phi) (N s/m) at valve angles in degrees."""
        phi = np.asarray(phi_deg, dtype=float)
        return damping_law_Ns_per_m(phi, self.fit_A_Ns_per_m, self.fit_k_per_deg, self.fit_c_Ns_per_m)

    def set_lines(self) -> list[str]:
        """The fit as `--set` lines, to apply it over any project configuration."""
        return [
            f"ankle.spring_k_N_per_m={self.spring_k_N_per_m:.1f}",
            f"ankle.preload_N={self.preload_N:.2f}",
            f"damper.fit_A_Ns_per_m={self.fit_A_Ns_per_m:.3f}",
            f"damper.fit_k_per_deg={self.fit_k_per_deg:.5f}",
            f"damper.fit_c_Ns_per_m={self.fit_c_Ns_per_m:.2f}",
        ]

    def config_snippet(self) -> str:
        """The fit as a partial project configuration: `--config` it as it is (what it leaves
        out takes configs/paper.yaml's values), or paste it into another file."""
        return (
            "ankle:\n"
            f"  spring_k_N_per_m: {self.spring_k_N_per_m:.1f}\n"
            f"  preload_N: {self.preload_N:.2f}\n"
            "damper:\n"
            f"  fit_A_Ns_per_m: {self.fit_A_Ns_per_m:.3f}\n"
            f"  fit_k_per_deg: {self.fit_k_per_deg:.5f}\n"
            f"  fit_c_Ns_per_m: {self.fit_c_Ns_per_m:.2f}   # R^2 = {self.r_squared:.4f}\n"
        )


def fit_damper(
    adjustment_deg: np.ndarray,
    displacement_m: np.ndarray,
    velocity_m_s: np.ndarray,
    force_N: np.ndarray,
    quasi_static_m_s: float = 1e-3,
) -> DamperFit:
    """The paper's three-stage fit (see module docstring)."""
    slow = np.abs(velocity_m_s) < quasi_static_m_s
    if slow.sum() < 2:
        raise ValueError(
            f"damper fit: {slow.sum()} quasi-static rows (|velocity| < {quasi_static_m_s} m/s); need >= 2"
        )
    design = np.column_stack([displacement_m[slow], np.ones(slow.sum())])
    (k_r, f0), *_ = np.linalg.lstsq(design, force_N[slow], rcond=None)
    moving = (~slow) & (velocity_m_s > 0)
    damping_force = force_N - (k_r * displacement_m + f0)
    angles = np.unique(adjustment_deg[moving])
    if angles.size < 3:
        raise ValueError(f"damper fit: {angles.size} adjustment angles with compression strokes; need >= 3")
    b = np.array([
        np.dot(velocity_m_s[sel], damping_force[sel]) / np.dot(velocity_m_s[sel], velocity_m_s[sel])
        for sel in (moving & (adjustment_deg == phi) for phi in angles)
    ])
    span = max(angles.max() - angles.min(), 1e-9)
    k0 = np.log(max(b.max() - b.min(), 1.0)) / span
    angles = angles.astype(float)
    (a, k, c), _ = curve_fit(
        damping_law_Ns_per_m, angles, b, p0=(max(b.min() * 0.2, 1.0), k0, b.min()), maxfev=20000
    )
    residual = b - damping_law_Ns_per_m(angles, a, k, c)
    r2 = 1.0 - np.sum(residual**2) / np.sum((b - b.mean()) ** 2)
    return DamperFit(float(k_r), float(f0), angles, b, float(a), float(k), float(c), float(r2))


def fit_damper_csv(
    path: Path, quasi_static_m_s: float = 1e-3, adjustment_max_deg: float = VALVE_RANGE_DEG
) -> DamperFit:
    """`fit_damper` on a bench-data CSV with the COLUMNS. An adjustment angle outside the
    valve's range 0..adjustment_max_deg is a typo in the data, refused (the fit would bend
    the law to it)."""
    data = {k: np.asarray(v) for k, v in read_numeric_csv(Path(path), COLUMNS).items()}
    phi = data["adjustment_deg"]
    outside = np.flatnonzero((phi < 0.0) | (phi > adjustment_max_deg))
    if outside.size:
        row = outside[0]
        raise ValueError(
            f"{path}: data row {row + 1}: adjustment_deg {phi[row]:g} is outside the valve's range "
            f"0..{adjustment_max_deg:g} deg (damper.adjustment_max_deg)"
            + (f" ({outside.size} rows outside in all)" if outside.size > 1 else "")
        )
    return fit_damper(
        data["adjustment_deg"], data["displacement_m"], data["velocity_m_s"], data["force_N"],
        quasi_static_m_s,
    )


def synthetic_bench_data(
    rng: np.random.Generator,
    fit_A: float = 74.41,
    fit_k: float = 0.02556,
    fit_c: float = 310.47,
    spring_k: float = 2000.0,
    preload: float = 20.0,
    noise_N: float = 2.0,
    angles_deg: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Compression tests generated from known coefficients with force noise (for tests/demo)."""
    angles = np.arange(0.0, 271.0, 30.0) if angles_deg is None else angles_deg
    rows = []
    x_qs = np.linspace(0.0, 0.02, 40)
    rows.append((np.zeros_like(x_qs), x_qs, np.full_like(x_qs, 1e-4), spring_k * x_qs + preload))
    for phi in angles:
        b = damping_law_Ns_per_m(float(phi), fit_A, fit_k, fit_c)
        v = np.linspace(0.005, 0.05, 25)
        x = rng.uniform(0.0, 0.02, v.size)
        rows.append((np.full_like(v, phi), x, v, spring_k * x + preload + b * v))
    phi, x, v, f = (np.concatenate(c) for c in zip(*rows))
    return {
        "adjustment_deg": phi, "displacement_m": x, "velocity_m_s": v,
        "force_N": f + rng.normal(0.0, noise_N, f.size),
    }
