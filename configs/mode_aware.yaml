# The mode-aware baseline's calibration (docs/mode-aware.md), the default of
# controllers.mode_aware.classes and feature_scale; written by
#   ankle calibrate --per-mode --out runs/calibrate   (then copied here)
# best RMSE over each mode's window on its second stride [deg]: level_slow 1.555, level 2.850,
#   level_fast 5.665, ramp_ascent 2.173, ramp_descent 3.057, stairs_ascent 10.234, stairs_descent 0.751
# centroids in stride_period_s, stance_fraction, fore_share_at_strike, foot_flat_angle_change_deg,
#   foot_flat_fraction, peak_fore_share
controllers:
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
