# The paper's set-up (Ge, Sun, Zhou: "A Sensorised Lattice Footplate for a Semi-Active
# Prosthetic Foot"). "paper" marks a value the paper gives; every other value is an estimate
# with its reason beside it. Units are in the key names.
seed: 0

ankle:
  link_a_m: 0.10          # estimate: not given; a ~10 cm link fits a 0.8 kg foot of CAD Fig. 1a
  link_h_m: 0.10          # estimate: as link_a_m (the damper spans both links obliquely)
  inertia_kg_m2: 0.01     # estimate: 0.8 kg foot at ~0.1 m radius of gyration; the damped
                          # response is quasi-static, so the result barely depends on it
  spring_k_N_per_m: 2000.0  # paper: quasi-static damper test
  preload_N: 20.0           # paper: quasi-static damper test
  end_stops:
    enabled: true
    plantarflexion_deg: 0.0   # estimate: the paper's simulated angle rests at 0 deg outside
                              # mid-stance; preload and a free one-way damper push it there
    dorsiflexion_deg: 25.0    # estimate: above the ~15 deg mid-stance peak with margin
    stiffness_Nm_per_rad: 5000.0 # estimate: a stiff printed stop, ~1 deg under a 100 N m peak
    damping_Nms_per_rad: 10.0    # estimate: settles the stop contact within a few ms

damper:
  fit_A_Ns_per_m: 74.41     # paper eq. 9
  fit_k_per_deg: 0.02556    # paper eq. 9
  fit_c_Ns_per_m: 310.47    # paper eq. 9 (R^2 = 0.9934)
  adjustment_max_deg: 270.0 # paper: 0..270 deg of valve adjustment

servo:
  travel_deg: 120.0       # paper: ~120 deg of servo (KST X06, +/-60 deg on 1000-2000 us)
  gear_ratio: 2.25        # paper: 120 deg of servo -> 270 deg of valve
  slew_deg_per_s: 400.0   # estimate: sibling KST X08 moves 60 deg in 0.15 s at 6 V
  latency_s: 0.02         # estimate: one 50 Hz servo refresh plus a serial hop

integrator:
  control_rate_hz: 100.0  # estimate: the prototype host's loop rate (hardware.yaml loop_rate_hz)
  step_s: 0.001           # integrator sub-step; accuracy held against Radau in the tests

gait:
  dataset: null           # a gait dataset folder (docs/gait-datasets.md); null: Bovi 2011, shipped
  body_mass_kg: 75.0      # paper: "a 75 kg adult" (prototype mass discussion)
  subject_height_m: 1.71  # data: mean height of the Bovi adult group
  task: Natural           # the dataset's condition; Bovi's Natural is the self-selected speed
  walking_speed_m_s: null # null: the task's own speed; a number interpolates XS..L
  stride_variability: 0.0 # 0: mean curves; 1: strides drawn with the data's SD
  torque_csv: null        # the paper used a digitised prosthetic torque: give yours here
  torque_unit: Nm_per_kg  # Nm or Nm_per_kg: torque_csv's column is then torque_Nm or torque_Nm_per_kg
  reference_csv: null     # a digitised reference angle (columns gait_pct, angle_deg)

controllers:
  feedforward:            # the paper's four adjustment points, from the first `ankle calibrate`
    points:                 # (10-55 % RMSE 2.47 deg today; README, "Calibrate")
      - {gait_pct: 0.00, damper_deg: 67.9}    # low at heel contact
      - {gait_pct: 9.33, damper_deg: 195.1}   # increased for dorsiflexion control
      - {gait_pct: 24.78, damper_deg: 270.0}  # high for mid-stance stabilisation
      - {gait_pct: 68.73, damper_deg: 114.6}  # reduced in late stance for unloading and reset
  # the mode-aware baseline's classes, from `ankle calibrate --per-mode` (docs/mode-aware.md);
  # best RMSE over each mode's window on its second stride [deg]: level_slow 1.555, level 2.850,
  # level_fast 5.665, ramp_ascent 2.173, ramp_descent 3.057, stairs_ascent 10.234, stairs_descent 0.751
  # centroids in stride_period_s, stance_fraction, fore_share_at_strike,
  # foot_flat_angle_change_deg, foot_flat_fraction, peak_fore_share
  mode_aware:
    classes:
      level_slow:
        mode: level
        speed_m_s: 0.9
        schedule:
          points:
          - {gait_pct: 0.0, damper_deg: 33.7041}
          - {gait_pct: 7.9338, damper_deg: 140.442}
          - {gait_pct: 20.5913, damper_deg: 270.0}
          - {gait_pct: 56.9994, damper_deg: 22.3343}
        centroid: [1.2661, 0.6242, 0.0559, 0.1287, 0.0673, 0.6314]
      level:
        mode: level
        speed_m_s: 1.3
        schedule:
          points:
          - {gait_pct: 0.0, damper_deg: 23.6902}
          - {gait_pct: 6.0174, damper_deg: 205.7031}
          - {gait_pct: 10.3091, damper_deg: 270.0}
          - {gait_pct: 56.3429, damper_deg: 101.5014}
        centroid: [1.0532, 0.6193, 0.0246, 0.1027, 0.0684, 0.6163]
      level_fast:
        mode: level
        speed_m_s: 1.8
        schedule:
          points:
          - {gait_pct: 0.0, damper_deg: 80.9794}
          - {gait_pct: 7.6717, damper_deg: 189.1125}
          - {gait_pct: 15.2244, damper_deg: 270.0}
          - {gait_pct: 55.1704, damper_deg: 44.6163}
        centroid: [0.8973, 0.5949, 0.0406, 0.1394, 0.0654, 0.5868]
      ramp_ascent:
        mode: ramp_ascent
        speed_m_s: null
        schedule:
          points:
          - {gait_pct: 0.0, damper_deg: 251.9695}
          - {gait_pct: 1.1594, damper_deg: 234.0686}
          - {gait_pct: 14.0259, damper_deg: 270.0}
          - {gait_pct: 56.0388, damper_deg: 58.4052}
        centroid: [1.0309, 0.5933, 0.1654, 0.074, 0.0111, 0.6483]
      ramp_descent:
        mode: ramp_descent
        speed_m_s: null
        schedule:
          points:
          - {gait_pct: 0.0, damper_deg: 180.7739}
          - {gait_pct: 18.5691, damper_deg: 175.5087}
          - {gait_pct: 25.5804, damper_deg: 24.1602}
          - {gait_pct: 66.2478, damper_deg: 46.3119}
        centroid: [0.9212, 0.5392, 0.1489, 0.7891, 0.0175, 0.6163]
      stairs_ascent:
        mode: stairs_ascent
        speed_m_s: null
        schedule:
          points:
          - {gait_pct: 0.0, damper_deg: 270.0}
          - {gait_pct: 13.963, damper_deg: 270.0}
          - {gait_pct: 49.639, damper_deg: 211.803}
          - {gait_pct: 55.623, damper_deg: 270.0}
        centroid: [1.5954, 0.539, 0.9454, 0.0, 0.004, 0.7123]
      stairs_descent:
        mode: stairs_descent
        speed_m_s: null
        schedule:
          points:
          - {gait_pct: 0.0, damper_deg: 213.7723}
          - {gait_pct: 16.2726, damper_deg: 172.0129}
          - {gait_pct: 30.792, damper_deg: 270.0}
          - {gait_pct: 67.7917, damper_deg: 212.475}
        centroid: [1.3662, 0.4974, 0.9794, 0.0, 0.0056, 0.618]
    feature_scale: [0.1468, 0.1172, 0.1191, 0.8847, 0.0107, 0.0393]
