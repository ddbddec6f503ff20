# For choosing between training variants at the paper's operating point without touching
# nominal: the conditions of nominal.yaml (75 kg, Natural speed, nominal servo and damper) on
# seeds that neither nominal, training evaluations, the pretraining dataset nor held-out use.
# Only the sensed-force noise differs between seeds, as in nominal.
description: paper conditions on seeds kept for choosing variants (75 kg, Natural speed)
seeds: {start: 710000, count: 10}
strides: 3
randomisation:
  force_noise_N: [5.0, 5.0]
