# Never used in training (refused as a training or choosing set): seeds outside every
# training block, the subjects of held-out.yaml (heavier and lighter, more sensor error, a
# slower and later servo) and walks from another chain than walks.yaml's: longer walks, other
# mode weights and dwell times, standing up to 6 s, level speeds to the data's edges.
description: unseen seeds, subjects and walks; body mass 45-120 kg, standing 2-6 s, level 0.85-1.95 m/s
seeds: {start: 910000, count: 20}
randomisation:
  body_mass_kg: [45.0, 120.0]
  stride_variability: [0.0, 1.0]
  force_noise_N: [5.0, 12.0]
  force_offset_N: [-20.0, 20.0]
  force_drift_N_per_s: [-3.0, 3.0]
  servo_slew_deg_per_s: [280.0, 450.0]
  servo_latency_s: [0.01, 0.05]
  damping_scale: [0.8, 1.2]
walk_chain:
  strides: 40
  start: level
  next:
    level: {level: 2.0, ramp_ascent: 1.0, ramp_descent: 1.0, stairs_ascent: 1.5, stairs_descent: 1.5, stand: 1.5}
    ramp_ascent: {level: 2.0, stairs_ascent: 2.0, stand: 1.0}
    ramp_descent: {level: 2.0, stairs_descent: 2.0, stand: 1.0}
    stairs_ascent: {level: 2.0, ramp_ascent: 2.0, stand: 1.0}
    stairs_descent: {level: 2.0, ramp_descent: 2.0, stand: 1.0}
    stand: {level: 2.0, ramp_ascent: 1.0, ramp_descent: 1.0, stairs_ascent: 1.0, stairs_descent: 1.0}
  dwell_strides: {level: [2, 10], ramp_ascent: [3, 8], ramp_descent: [3, 8], stairs_ascent: [3, 8], stairs_descent: [3, 8]}
  stand_seconds: [2.0, 6.0]
  level_speed_m_s: [0.85, 1.95]
