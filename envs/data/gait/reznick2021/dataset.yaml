# Written by scripts/import_locomotion_modes.py; derived values: docs/gait-datasets.md
name: reznick2021-speed-transitions
source: E. Reznick, K.R. Embry, R. Neuman, E. Bolivar-Nieto, N.P. Fey, R.D. Gregg (2021). Lower-limb kinematics
  and kinetics during continuously varying human locomotion. Sci. Data 8:282, doi:10.1038/s41597-021-01057-9.
  Accelerating and decelerating treadmill strides pooled over rates and inclines, 10 subjects, phase-normalised
  by LocoHub (github.com/jmontp/LocoHub, docs/datasets/aggregate_previews/um21/transition_70dd37c1.json).
licence: open-access data descriptor (Sci. Data); the data record's licence was not checked (expected
  CC-BY-4.0); acknowledge LocoHub
body_mass_kg: 74.6
height_m: 1.72
conditions:
  speed_change:
    file: speed_change.csv
    stride_time_s: 1.2421
    stride_time_sd_s: 0.1081
    stance_pct: 66.67
    description: walk_speed_transition_pooled; stance from the force, stride time from the swing rule
      (docs/gait-datasets.md)
