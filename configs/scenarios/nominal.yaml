# The paper's conditions: a 75 kg adult at self-selected speed, mean curves, the nominal servo
# and damper; only the sensed-force noise differs between seeds.
description: paper conditions (75 kg, Natural speed, nominal servo and damper)
seeds: {start: 0, count: 10}
strides: 3
randomisation:
  force_noise_N: [5.0, 5.0]     # cf. the paper's test MAE of 3.79 N
