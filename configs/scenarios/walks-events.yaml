# The gait-event benchmark's walks (`ankle sensing events`, docs/gait-events.md): a random
# walk per seed over level walking at changing speeds, ramps, stairs and standing, every mode
# reached from level walking and back, so each mode, its transitions and the first strides
# after standing all have strides. The magnetometer simulator senses them (the subjects'
# Gaussian sensor terms do not apply); seeds no training or held-out set uses.
description: gait-event benchmark walks (level 0.85-1.95 m/s, ramps, stairs, standing 2-5 s); body mass 50-110 kg
seeds: {start: 700000, count: 8}
randomisation:
  body_mass_kg: [50.0, 110.0]
  stride_variability: [0.0, 1.0]
walk_chain:
  strides: 40
  start: level
  next:
    level: {level: 1.0, ramp_ascent: 1.0, ramp_descent: 1.0, stairs_ascent: 1.0, stairs_descent: 1.0, stand: 1.0}
    ramp_ascent: {level: 2.0, stand: 1.0}
    ramp_descent: {level: 2.0, stand: 1.0}
    stairs_ascent: {level: 2.0, stand: 1.0}
    stairs_descent: {level: 2.0, stand: 1.0}
    stand: {level: 2.0, ramp_ascent: 1.0, ramp_descent: 1.0, stairs_ascent: 1.0, stairs_descent: 1.0}
  dwell_strides: {level: [3, 6], ramp_ascent: [3, 6], ramp_descent: [3, 6], stairs_ascent: [3, 6], stairs_descent: [3, 6]}
  stand_seconds: [2.0, 5.0]
  level_speed_m_s: [0.85, 1.95]
