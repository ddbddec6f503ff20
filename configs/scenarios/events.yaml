# The gait-event benchmark's subjects (`ankle sensing events`, docs/gait-events.md): each of
# Bovi et al. 2011's tasks as a mode of its own, level walking at the slowest (XS), natural and
# fastest (L) speed, stairs and toe / heel walking. The magnetometer simulator senses them.
description: gait-event benchmark, one group per task; body mass 50-110 kg, stride variability
seeds: {start: 700000, count: 8}
strides: 20
randomisation:
  body_mass_kg: [50.0, 110.0]
  stride_variability: [0.0, 1.0]
gait:
  conditions: [Natural, XS, L, Ascending, Descending, Toe, Heel]
