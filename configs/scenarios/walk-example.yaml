# One walk for every seed (the example of docs/walks.md): level, a ramp up, standing, stairs
# down, faster level walking, under the paper's conditions (75 kg, nominal servo and damper).
description: level 1.2 m/s, ramp up, 3 s standing, stairs down, level 1.6 m/s (paper conditions)
seeds: {start: 0, count: 5}
randomisation:
  force_noise_N: [5.0, 5.0]
walk:
  - {mode: level, speed_m_s: 1.2, strides: 5}
  - {mode: ramp_ascent, strides: 4}
  - {mode: stand, seconds: 3}
  - {mode: stairs_descent, strides: 6}
  - {mode: level, speed_m_s: 1.6, strides: 4}
