# OpenSim's subject01, both feet (docs/lab-files.md), once imported by
# `ankle gait import --trials docs/examples/lab-files/trials.csv ... --out runs/gait/opensim-subject01`
# from the repository's root. Each stride is walked at its subject's own mass (72.6 kg).
description: OpenSim's example walk (subject01), right and left strides
seeds: {start: 0, count: 10}
strides: 2
gait: {dataset: ../../../runs/gait/opensim-subject01, subjects: [S01]}
randomisation: {body_mass_kg: condition}
