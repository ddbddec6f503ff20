# The training distribution of walks (envs/walks.py, docs/walks.md): a random walk per seed
# over level walking at changing speeds, ramps, stairs and standing, under the subject ranges
# of randomised.yaml. Episodes of `gym.make(..., scenario="walks")` draw a new walk each.
description: random walks (level at 0.9-1.8 m/s, ramps, stairs, standing 1-4 s), training subjects
seeds: {start: 2000, count: 20}
randomisation:
  body_mass_kg: [50.0, 110.0]
  stride_variability: [0.0, 1.0]
  force_noise_N: [2.0, 10.0]
  force_offset_N: [-15.0, 15.0]
  force_drift_N_per_s: [-2.0, 2.0]
  servo_slew_deg_per_s: [300.0, 500.0]
  servo_latency_s: [0.0, 0.04]
  damping_scale: [0.85, 1.15]
walk_chain:
  strides: 30
  start: level
  next:
    level: {level: 1.0, ramp_ascent: 1.0, ramp_descent: 1.0, stairs_ascent: 1.0, stairs_descent: 1.0, stand: 1.0}
    ramp_ascent: {level: 3.0, stairs_ascent: 1.0, stand: 0.5}
    ramp_descent: {level: 3.0, stairs_descent: 1.0, stand: 0.5}
    stairs_ascent: {level: 3.0, ramp_ascent: 1.0, stand: 0.5}
    stairs_descent: {level: 3.0, ramp_descent: 1.0, stand: 0.5}
    stand: {level: 4.0, ramp_ascent: 0.5, ramp_descent: 0.5, stairs_ascent: 0.5, stairs_descent: 0.5}
  dwell_strides: {level: [3, 8], ramp_ascent: [2, 6], ramp_descent: [2, 6], stairs_ascent: [2, 6], stairs_descent: [2, 6]}
  stand_seconds: [1.0, 4.0]
  level_speed_m_s: [0.9, 1.8]
