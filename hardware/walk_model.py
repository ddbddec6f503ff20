"""The prototype without its boards: the ankle model walked at the control rate under a servo
angle, and the foot's sensor session, whose channels the boards' frames are made from.

One sensor session over the whole run, as on the prototype: its offsets are drawn once, and
its drift, temperature path, hysteresis and creep carry on from stride to stride. A stride's
samples (true forces, raw channels, temperature) are read when the stride begins, one row per
control step plus its end, which is the next stride's first row. With `rest_s` the foot
first rests unloaded (the ankle still, the session read at zero force) until that long after
the first servo command, so a deployer can take its tare, then walks.

Shared by the Python emulator (`hardware/emulator.py`), which interpolates frames between
rows, and the simavr plant (`hardware/simavr_plant.py`), whose simulated chips sample the
field at their own conversion instants.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.atomic_dir import write_file
from agents.project_config import ProjectConfig
from envs.simulator import S_SERVO, S_THETA, AnkleBatch
from sensing.magnetometer import FootSensor, SensorSession

# One row per control step (WalkModel.steps): the time the step reaches, the servo angle it was
# stepped under, the servo horn's angle after it, the ankle and its reference, the gait %, the
# stride (-1 while resting), its stance % and the true forces.
STEP_COLUMNS = (
    "t_s", "command_servo_deg", "servo_deg", "ankle_deg", "theta_ref_deg", "gait_pct", "stride",
    "stance_pct", "force_rear_N", "force_fore_N",
)


@dataclass
class StrideSamples:
    """What the frames of one stride are interpolated from, one row per control step plus the
    stride's end (which is the next stride's start): true forces (rows, 2) N [rear, fore], the
    session's raw channels (rows, 30) uT and the chips' temperature (rows,) degC."""

    forces_N: np.ndarray
    channels_uT: np.ndarray
    temperature_degC: np.ndarray

    def last(self) -> StrideSamples:
        return StrideSamples(self.forces_N[-1:], self.channels_uT[-1:], self.temperature_degC[-1:])

    def then(self, later: StrideSamples) -> StrideSamples:
        """These rows followed by `later`'s."""
        return StrideSamples(
            np.vstack([self.forces_N, later.forces_N]),
            np.vstack([self.channels_uT, later.channels_uT]),
            np.concatenate([self.temperature_degC, later.temperature_degC]),
        )


class WalkModel:
    """One ankle walked under servo angles, with its sensor session (module docstring)."""

    def __init__(
        self, cfg: ProjectConfig, batch: AnkleBatch, session_rng: np.random.Generator, rest_s: float = 0.0
    ) -> None:
        self.batch = batch  # one ankle, reset: its subject and walk chosen by the caller
        self.sensor_session = SensorSession(
            FootSensor(cfg.sensing.foot), cfg.integrator.control_rate_hz, session_rng
        )
        # the stride boundary's sample, read once: the end of one stride's last interval and
        # the start of the next stride (the same instant)
        self._boundary = self._read_session(self._stride_forces_N()[:1])
        self.rest_s = rest_s
        self.resting = rest_s > 0.0
        self.samples = self._boundary.then(self._boundary) if self.resting else self._stride_samples()
        self.previous_ankle_deg = self.ankle_deg()
        self.steps: list[tuple[float, ...]] = []

    def ankle_deg(self) -> float:
        return float(np.degrees(self.batch.state[0, S_THETA]))

    def _stride_forces_N(self) -> np.ndarray:
        """True forces (steps + 1, 2) of the current stride, its end sample included."""
        b = self.batch
        n = int(b.steps_in_stride[0]) + 1
        return np.column_stack([b.force_rear_N[0, :n], b.force_fore_N[0, :n]])

    def _read_session(self, forces_N: np.ndarray) -> StrideSamples:
        """The session's next samples for true forces (T, 2)."""
        temperature = self.sensor_session.temperature_degC(forces_N.shape[0])
        channels = self.sensor_session.read(forces_N, temperature_degC=temperature)
        return StrideSamples(forces_N, channels, temperature)

    def _stride_samples(self) -> StrideSamples:
        """The current stride's samples: the boundary sample the last stride (or the rest)
        ended on, then this stride's own; its last row becomes the next boundary."""
        samples = self._boundary.then(self._read_session(self._stride_forces_N()[1:]))
        self._boundary = samples.last()
        return samples

    def step(self, servo_deg: float, since_first_command_s: float, t_s: float) -> None:
        """One control step at t_s: the rest (the session read at zero force, the ankle still)
        until `rest_s` after the first command (-inf: none yet), or the ankle model's step under
        `servo_deg`, with a new stride's samples when one begins; recorded in `steps`."""
        self._advance(servo_deg, since_first_command_s)
        b = self.batch
        forces = (0.0, 0.0) if self.resting else (b.current(b.force_rear_N)[0], b.current(b.force_fore_N)[0])
        self.steps.append((
            t_s, servo_deg, float(b.state[0, S_SERVO]), self.ankle_deg(),
            float(b.current(b.theta_ref_deg)[0]), float(b.current(b.gait_pct)[0]),
            -1 if self.resting else int(b.stride_count[0]),
            float(b.current_stance_pct[0]), *map(float, forces),
        ))

    def _advance(self, servo_deg: float, since_first_command_s: float) -> None:
        self.previous_ankle_deg = self.ankle_deg()
        if self.resting:
            if since_first_command_s < self.rest_s:
                self._boundary = self._read_session(np.zeros((1, 2)))
                self.samples = self._boundary.then(self._boundary)
                return
            self.resting = False  # the first stride starts on the rest's last sample
            self.samples = self._stride_samples()
            return
        self.batch.step(np.array([servo_deg]))
        if self.batch.step_index[0] == 0:  # a new stride began
            self.samples = self._stride_samples()

    def write_steps(self, path: Path) -> None:
        """`steps` as CSV (STEP_COLUMNS), replaced atomically."""
        rows = "".join(",".join(f"{v:.9g}" for v in row) + "\n" for row in self.steps)
        write_file(path, ",".join(STEP_COLUMNS) + "\n" + rows)

    def at(self, fraction: float) -> tuple[np.ndarray, tuple[float, float, float, int]]:
        """The chips' (10, 4) t, x, y, z at `fraction` (0..1) of the way from this control step's
        row to the next, and the truth (rear N, fore N, ankle deg: from the last step's angle to
        this one's; the stride's label, envs.walks.STRIDE_LABELS)."""
        k = 0 if self.resting else int(self.batch.step_index[0])
        x = self.samples

        def lerp(rows: np.ndarray) -> np.ndarray:
            return (1 - fraction) * rows[k] + fraction * rows[k + 1]

        channels = lerp(x.channels_uT).reshape(-1, 3)
        values = np.hstack([np.full((channels.shape[0], 1), lerp(x.temperature_degC)), channels])
        ankle_deg = (1 - fraction) * self.previous_ankle_deg + fraction * self.ankle_deg()
        rear, fore = lerp(x.forces_N)
        return values, (float(rear), float(fore), ankle_deg, int(self.batch.stride_label[0]))
