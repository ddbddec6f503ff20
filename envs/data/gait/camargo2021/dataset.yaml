# Written by scripts/import_locomotion_modes.py; derived values: docs/gait-datasets.md
name: camargo2021-pooled-modes
source: 'J. Camargo, A. Ramanathan, W. Flanagan, A. Young (2021). A comprehensive, open-source dataset
  of lower limb biomechanics in multiple conditions of stairs, ramps, and level-ground ambulation and
  transitions. J. Biomech. 119:110320, doi:10.1016/j.jbiomech.2021.110320 (data: doi:10.17632/x78gzbp7n4.3,
  gwtkr3hv7r.3, svzfpxr3fy.3). Pooled mean and SD over 15 subjects'' means (13 for transitions), phase-normalised
  by LocoHub (github.com/jmontp/LocoHub, docs/datasets/aggregate_previews/gt21/).'
licence: CC-BY-4.0 (the Mendeley Data records); attribute Camargo et al., acknowledge LocoHub
body_mass_kg: 75.0
conditions:
  level:
    file: level.csv
    stride_time_s: 1.0827
    stride_time_sd_s: 0.0942
    stance_pct: 61.76
    description: level_walking; stance from the force, stride time from the swing rule (docs/gait-datasets.md)
  ramp_ascent:
    file: ramp_ascent.csv
    stride_time_s: 1.0344
    stride_time_sd_s: 0.09
    stance_pct: 59.98
    description: incline_walking_pooled; stance from the moment, stride time from the swing rule (docs/gait-datasets.md)
  ramp_descent:
    file: ramp_descent.csv
    stride_time_s: 0.9237
    stride_time_sd_s: 0.0804
    stance_pct: 55.18
    description: decline_walking_pooled; stance from the moment, stride time from the swing rule (docs/gait-datasets.md)
  stairs_ascent:
    file: stairs_ascent.csv
    stride_time_s: 1.6686
    stride_time_sd_s: 0.149
    stance_pct: 58.79
    description: stair_ascent_pooled; stance from the moment, stride time Bovi's Ascending (measured)
      (docs/gait-datasets.md)
  stairs_descent:
    file: stairs_descent.csv
    stride_time_s: 1.3795
    stride_time_sd_s: 0.1573
    stance_pct: 51.01
    description: stair_descent_pooled; stance from the moment, stride time Bovi's Descending (measured)
      (docs/gait-datasets.md)
  transition:
    file: transition.csv
    stride_time_s: 1.0146
    stride_time_sd_s: 0.0883
    stance_pct: 59.2
    description: transition_pooled; stance from the moment, stride time from the swing rule (docs/gait-datasets.md)
