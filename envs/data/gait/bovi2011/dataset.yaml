# Bovi et al. 2011 adult reference curves in the gait dataset format (docs/gait-datasets.md).
# Converted from the supplementary spreadsheet; per-task parameters in parameters.csv.
# walking_speed_m_s = the paper's speed / body height times the group's mean height 1.71 m.
name: bovi2011-adults
source: 'G. Bovi, M. Rabuffetti, P. Mazzoleni, M. Ferrarin, "A multiple-task gait analysis approach: kinematic,
  kinetic and EMG reference data for healthy young and adult subjects", Gait & Posture 33 (2011) 6-13,
  doi 10.1016/j.gaitpost.2010.08.009, supplementary spreadsheet mmc3.xls (adult group, 20 subjects)'
licence: published supplementary data of the article; cite the paper when you use it
body_mass_kg: 68.5
height_m: 1.71
speed_conditions:
- XS
- S
- M
- L
conditions:
  Natural:
    file: Natural.csv
    stride_time_s: 1.10074
    stride_time_sd_s: 0.09564
    stance_pct: 62.64101
    walking_speed_m_s: 1.2202218
    description: level walking, self-selected speed
  XS:
    file: XS.csv
    stride_time_s: 1.38938
    stride_time_sd_s: 0.18177
    stance_pct: 65.35657
    walking_speed_m_s: 0.8423326619999999
    description: level walking, very slow
  S:
    file: S.csv
    stride_time_s: 1.09789
    stride_time_sd_s: 0.06722
    stance_pct: 62.67042
    walking_speed_m_s: 1.193404554
    description: level walking, slow
  M:
    file: M.csv
    stride_time_s: 0.97804
    stride_time_sd_s: 0.05947
    stance_pct: 61.70702
    walking_speed_m_s: 1.493302815
    description: level walking, medium
  L:
    file: L.csv
    stride_time_s: 0.85465
    stride_time_sd_s: 0.06656
    stance_pct: 59.12613
    walking_speed_m_s: 1.9740744449999998
    description: level walking, fast
  Toe:
    file: Toe.csv
    stride_time_s: 1.09541
    stride_time_sd_s: 0.12305
    stance_pct: 62.1809
    walking_speed_m_s: 1.087623099
    description: toe walking
  Heel:
    file: Heel.csv
    stride_time_s: 1.01869
    stride_time_sd_s: 0.12215
    stance_pct: 58.59934
    walking_speed_m_s: 0.7217212319999999
    description: heel walking
  Ascending:
    file: Ascending.csv
    stride_time_s: 1.66865
    stride_time_sd_s: 0.149
    stance_pct: 69.04192
    walking_speed_m_s: 0.47258175599999996
    description: stair ascent
  Descending:
    file: Descending.csv
    stride_time_s: 1.37947
    stride_time_sd_s: 0.15732
    stance_pct: 69.98922
    walking_speed_m_s: 0.467216289
    description: stair descent
