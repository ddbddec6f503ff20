"""The curves of an imported gait dataset, one line per condition, for docs/lab-files.md.

python docs/experiments/lab_files_curves.py runs/gait/opensim-subject01 docs/figures/lab_files_curves.png
"""

from __future__ import annotations

import sys
from pathlib import Path

from agents.plots import dataset_curves_figure, save
from envs.gait_dataset import load_dataset

if __name__ == "__main__":
    dataset = load_dataset(Path(sys.argv[1]))
    print(save(dataset_curves_figure(dataset), Path(sys.argv[2])))
