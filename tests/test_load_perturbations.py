"""The magnetometer simulator's load perturbations (force noise, module cross-talk, fore-aft
shear, off-axis load): off by default and then invisible, and each one what it says."""

from __future__ import annotations

import numpy as np
import pytest

from configs.loader import load_model
from configs.schema import ConfigError
from sensing.magnetometer import FootSensor, SensorSession, dipole_field_T, perturbed_loads
from sensing.sensing_config import FootSensingConfig, LatticeConfig, LoadPerturbationConfig


def _gait_loads(n: int = 300) -> np.ndarray:
    t = np.arange(n) / 100.0
    rear = 400.0 * np.clip(np.sin(2 * np.pi * t), 0.0, None)
    fore = 300.0 * np.clip(np.sin(2 * np.pi * t - 0.5), 0.0, None)
    return np.column_stack([rear, fore])


def _read(foot: FootSensingConfig, forces: np.ndarray, seed: int = 3, **kw) -> np.ndarray:
    return SensorSession(FootSensor(foot), 100.0, np.random.default_rng(seed)).read(forces, **kw)


def test_off_by_default_the_loads_pass_untouched_and_nothing_is_drawn():
    forces = _gait_loads()
    rng = np.random.default_rng(0)
    before = rng.bit_generator.state
    out, shear = perturbed_loads(forces, None, LoadPerturbationConfig(), rng)
    assert out is forces and shear is None and rng.bit_generator.state == before
    zeros = LoadPerturbationConfig(
        force_noise_N=0.0, module_cross_talk_fraction=0.0, shear_ap_N_per_N=0.0, shear_ml_N_per_N=0.0
    )
    np.testing.assert_array_equal(
        _read(FootSensingConfig(), forces), _read(FootSensingConfig(perturbation=zeros), forces)
    )


def test_the_force_models_are_trained_and_cached_without_the_perturbations():
    from agents.project_config import ProjectConfig
    from envs.force_sensing import default_force_model_dir

    cfg = ProjectConfig()
    shaken = cfg.sensing.foot.model_copy(update={"perturbation": LoadPerturbationConfig(force_noise_N=20.0)})
    key = default_force_model_dir(cfg, cfg.sensing.foot, cfg.sensing.force_model)
    assert default_force_model_dir(cfg, shaken, cfg.sensing.force_model) == key
    assert shaken.unperturbed() == cfg.sensing.foot


def test_force_noise_reaches_the_field_through_the_lattice_slope():
    """At a steady 300 N the centre z channel's SD is the chip noise and the load noise times
    the field's slope dB/dF (from the noise-free field), added in quadrature."""
    lattice = LatticeConfig(hysteresis_fraction=0.0)
    foot = FootSensingConfig(lattice=lattice, perturbation=LoadPerturbationConfig(force_noise_N=15.0))
    foot.magnetometer.drift_uT_per_sqrt_s = 0.0
    sensor = FootSensor(foot)
    forces = np.full((4000, 2), 300.0)
    z = 2  # centre magnetometer, z axis, rearfoot module
    slope = (sensor.true_field_uT(np.array([[301.0, 300.0]]), hysteresis=False)[0, z]
             - sensor.true_field_uT(np.array([[299.0, 300.0]]), hysteresis=False)[0, z]) / 2.0
    expected = np.hypot(foot.magnetometer.noise_z_uT, 15.0 * slope)
    sd = _read(foot, forces)[:, z].std()
    assert abs(slope) * 15.0 > 2 * foot.magnetometer.noise_z_uT  # the load noise dominates
    assert sd == pytest.approx(expected, rel=0.08)
    rest = _read(foot, np.zeros((400, 2)))[:, z]  # an unloaded module (a tare's rest) feels none
    assert rest.std() == pytest.approx(foot.magnetometer.noise_z_uT, rel=0.15)


def test_module_cross_talk_moves_a_share_of_each_load_to_the_other_module():
    out, _ = perturbed_loads(
        np.array([[100.0, 0.0], [40.0, 60.0]]), None,
        LoadPerturbationConfig(module_cross_talk_fraction=0.1), np.random.default_rng(0),
    )
    np.testing.assert_allclose(out, [[90.0, 10.0], [42.0, 58.0]])  # totals kept
    forces = np.column_stack([np.linspace(0, 600, 200), np.zeros(200)])  # rearfoot only
    coupled = FootSensingConfig(perturbation=LoadPerturbationConfig(module_cross_talk_fraction=0.1))
    shared = np.column_stack([0.9 * forces[:, 0], 0.1 * forces[:, 0]])
    np.testing.assert_array_equal(_read(coupled, forces), _read(FootSensingConfig(), shared))


def test_shear_brakes_under_the_rearfoot_and_propels_under_the_forefoot():
    forces = _gait_loads()
    shear = LoadPerturbationConfig(shear_ap_N_per_N=0.2, shear_ml_N_per_N=0.05)
    sheared = FootSensingConfig(perturbation=shear)
    explicit = np.stack(
        [np.column_stack([-0.2 * forces[:, 0], 0.05 * forces[:, 0]]),
         np.column_stack([0.2 * forces[:, 1], 0.05 * forces[:, 1]])], axis=1,
    )
    plain = _read(FootSensingConfig(), forces, shear_N=explicit)
    np.testing.assert_array_equal(_read(sheared, forces), plain)


def test_a_shear_load_moves_the_magnets_by_the_compliance():
    """The field under 100 N of fore-aft shear on an unloaded module is the dipole field of
    magnets displaced 100 N x shear_compliance along x, from the rest layout."""
    foot = FootSensingConfig(cross_talk=False)
    sensor = FootSensor(foot)
    shear = np.zeros((1, 2, 2))
    shear[0, 0, 0] = 100.0
    field = sensor.true_field_uT(np.zeros((1, 2)), shear_N=shear, hysteresis=False)[0, :15]
    module = sensor.modules[0]
    moved = module.magnets_rest_m.copy()
    moved[:, 0] += 100.0 * foot.lattice.shear_compliance_mm_per_N * 1e-3
    expected = dipole_field_T(module.sensors_m, moved, foot.lattice.magnet_moment_A_m2).ravel() * 1e6
    np.testing.assert_allclose(field, expected, rtol=1e-12)
    rest = sensor.true_field_uT(np.zeros((1, 2)), hysteresis=False)[0, :15]
    assert np.abs(field - rest).max() > 100.0  # a visible change against 3-6 uT of noise


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("force_noise_N", -1.0, "greater than or equal"),
        ("module_cross_talk_fraction", 0.7, "less than or equal"),
        ("shear_ap_N_per_N", 2.0, "less than or equal"),
    ],
)
def test_bad_perturbations_name_the_field(key, value, words):
    from agents.project_config import ProjectConfig

    with pytest.raises(ConfigError, match=rf"sensing\.foot\.perturbation\.{key}.*{words}"):
        load_model(None, [f"sensing.foot.perturbation.{key}={value}"], ProjectConfig)
