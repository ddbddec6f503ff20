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
  # mode_aware: the mode-aware baseline's classes ship in configs/mode_aware.yaml (its default)
