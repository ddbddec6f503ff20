# The training distribution (randomised.yaml) with the servo latency fixed at the paper's
# 20 ms (docs/headline_summary.md, eighth round).
description: randomised with the servo latency fixed at 20 ms
seeds: {start: 1000, count: 20}
strides: 3
randomisation:
  body_mass_kg: [50.0, 110.0]
  walking_speed_m_s: all          # XS..L of the gait data for the configured height
  stride_variability: [0.0, 1.0]  # up to the data's stride-to-stride SD
  force_noise_N: [2.0, 10.0]
  force_offset_N: [-15.0, 15.0]
  force_drift_N_per_s: [-2.0, 2.0]
  servo_slew_deg_per_s: [300.0, 500.0]
  servo_latency_s: [0.02, 0.02]
  damping_scale: [0.85, 1.15]     # the damper fit's error
