# For choosing between variants on curves that are not Bovi et al.'s: Camargo et al. 2021's
# level walking (envs/data/gait/camargo2021, pooled over 15 subjects; CC BY 4.0) under the
# training distribution's subject ranges, on seeds no other set uses. Never for reporting.
description: Camargo 2021 level walking, training subject ranges (variant choice only)
seeds: {start: 720000, count: 20}
strides: 3
gait: {dataset: ../../envs/data/gait/camargo2021, conditions: [level]}
randomisation:
  body_mass_kg: [50.0, 110.0]
  stride_variability: [0.0, 1.0]
  force_noise_N: [2.0, 10.0]
  force_offset_N: [-15.0, 15.0]
  force_drift_N_per_s: [-2.0, 2.0]
  servo_slew_deg_per_s: [300.0, 500.0]
  servo_latency_s: [0.0, 0.04]
  damping_scale: [0.85, 1.15]
