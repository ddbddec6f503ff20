"""`render_mode="rgb_array"` frames: the ankle angle against the reference over the current
stride, and the damper (valve) angle beneath, drawn with matplotlib off screen."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402

FRAME_SIZE_PX = (480, 360)  # width, height: even sizes suit video encoders


class StrideView:
    """Collects one stride's samples (gait %, angle, reference, damper) and draws them."""

    def __init__(self, valve_range_deg: float) -> None:
        width, height = FRAME_SIZE_PX
        self.fig, (self.ax_angle, self.ax_damper) = plt.subplots(
            2, 1, figsize=(width / 100, height / 100), dpi=100, sharex=True,
            gridspec_kw={"height_ratios": [2, 1]},
        )
        self.canvas = FigureCanvasAgg(self.fig)
        (self.ref_line,) = self.ax_angle.plot([], [], "k--", lw=1.2, label="reference")
        (self.angle_line,) = self.ax_angle.plot([], [], lw=1.6, label="ankle")
        (self.damper_line,) = self.ax_damper.plot([], [], color="tab:red", lw=1.4)
        self.ax_angle.set_xlim(0, 100)
        self.ax_angle.set_ylim(-25, 25)
        self.ax_angle.set_ylabel("angle [deg]")
        self.ax_angle.legend(loc="lower left", fontsize=7)
        self.ax_damper.set_ylim(-10, valve_range_deg + 10)
        self.ax_damper.set_ylabel("damper [deg]")
        self.ax_damper.set_xlabel("gait cycle [%]")
        for ax in (self.ax_angle, self.ax_damper):
            ax.grid(alpha=0.3)
        self.ax_angle.set_title("stride 1, t = 0.00 s", fontsize=8)  # room for frame()'s titles
        self.fig.tight_layout()
        self.samples: list[tuple[float, float, float, float]] = []

    def add(self, gait_pct: float, theta_deg: float, theta_ref_deg: float, damper_deg: float) -> None:
        """One control step; a gait % below the last one starts a new stride."""
        if self.samples and gait_pct < self.samples[-1][0]:
            self.samples.clear()
        self.samples.append((gait_pct, theta_deg, theta_ref_deg, damper_deg))

    def frame(self, title: str) -> np.ndarray:
        """The current stride as an RGB array (height, width, 3) of uint8."""
        data = np.array(self.samples or [(0.0, 0.0, 0.0, 0.0)])
        self.ref_line.set_data(data[:, 0], data[:, 2])
        self.angle_line.set_data(data[:, 0], data[:, 1])
        self.damper_line.set_data(data[:, 0], data[:, 3])
        self.ax_angle.set_title(title, fontsize=8)
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        plt.close(self.fig)
