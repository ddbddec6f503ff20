description: the paper's conditions with the body mass of the training range
seeds: {start: 720000, count: 8}
strides: 3
randomisation:
  force_noise_N: [5.0, 5.0]
  body_mass_kg: [50.0, 110.0]
