# The worked example's three subjects (docs/examples/gait-import/README.md), once imported
# by `ankle gait import ... --out runs/gait/my-lab` from the repository's root.
description: three example subjects (Bovi 2011 XS, Natural and L curves at 62, 75 and 90 kg)
seeds: {start: 0, count: 5}
strides: 2
gait: {dataset: ../../../runs/gait/my-lab, conditions: [S01, S02, S03]}
