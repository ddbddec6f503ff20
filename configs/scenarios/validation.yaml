# For choosing between training variants without touching held-out: the training distribution
# (the ranges of randomised.yaml) on seeds that neither training evaluations, the pretraining
# dataset nor held-out use.
description: training distribution on seeds kept for choosing variants (body mass 50-110 kg, all speeds)
seeds: {start: 700000, count: 20}
strides: 3
randomisation:
  body_mass_kg: [50.0, 110.0]
  walking_speed_m_s: all
  stride_variability: [0.0, 1.0]
  force_noise_N: [2.0, 10.0]
  force_offset_N: [-15.0, 15.0]
  force_drift_N_per_s: [-2.0, 2.0]
  servo_slew_deg_per_s: [300.0, 500.0]
  servo_latency_s: [0.0, 0.04]
  damping_scale: [0.85, 1.15]
