# Never used in training: seeds outside every training block, and conditions a little beyond
# the training ranges (heavier and lighter subjects, more sensor error, a slower servo).
description: unseen seeds; body mass 45-120 kg, more sensor error, slower and later servo
seeds: {start: 900000, count: 20}
strides: 3
randomisation:
  body_mass_kg: [45.0, 120.0]
  walking_speed_m_s: all
  stride_variability: [0.0, 1.0]
  force_noise_N: [5.0, 12.0]
  force_offset_N: [-20.0, 20.0]
  force_drift_N_per_s: [-3.0, 3.0]
  servo_slew_deg_per_s: [280.0, 450.0]
  servo_latency_s: [0.01, 0.05]
  damping_scale: [0.8, 1.2]
