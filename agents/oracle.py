"""The oracle: with full knowledge of every stride, the servo commands that minimise the
early-to-mid-stance tracking error under the servo's travel, slew and latency.

No controller of this damper can do better than the true optimum, so the oracle marks the
limit in `ankle compare`. For each ankle, stride by stride, the command is parameterised by
knots every `knot_spacing_pct` of the gait cycle up to `last_knot_pct` (linear in between,
held after), bounded by the servo's travel; the slew limit and latency act in the simulator
itself, on copies of the ankle (`AnkleBatch.clone_ankle`), so the optimiser sees exactly what
the run will do. Differential evolution (scipy, vectorised: one copy of the ankle per
candidate) searches the knots; several restarts with different seeds report how far from
optimal the answer may be (`restart_spread_deg`).

The oracle is a limit only if it is never worse than what it is compared with, so every
baseline in `controllers.oracle.seed_controllers` (the feedforward schedule on both clocks,
the rule-based map, fixed settings) is first run on a copy of the ankle: its command
sequence for each stride, projected onto the knots (least squares), seeds each restart's
initial population, and the sequence itself stands as a candidate beside the optimiser's
answer. A stride's plan is thus never worse than any baseline's commands from the same state.

For a warm start (`agents/pretrain.py`) the plan is made under the constraints a residual
policy has: after the last knot the command follows the schedule (`tail: schedule`), and a
small tie-break toward the schedule (`schedule_weight`) settles the knots the window cannot
feel, which would otherwise keep whatever the search left there.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import differential_evolution
from scipy.stats import qmc

from agents.controllers import Controller, ControllerInput, PlanReport
from agents.project_config import OracleConfig
from agents.rollout import run_strides
from envs.metrics import mode_window_pct
from envs.simulator import S_THETA, AnkleBatch


def knots_to_commands(knots_deg: np.ndarray, knot_pct: np.ndarray, gait_pct: np.ndarray) -> np.ndarray:
    """Servo commands (candidates, steps) from knot values (candidates, knots)."""
    return np.stack([np.interp(gait_pct, knot_pct, k) for k in knots_deg])


def stride_costs(start: AnkleBatch, commands_deg: np.ndarray) -> np.ndarray:
    """RMSE over 10-55 % of the current stride for each candidate command sequence, each run on
    its own copy of the single ankle in `start` (which is left untouched). The copies stop
    at the window's end: nothing after it changes this stride's cost."""
    return run_stride(start.clone_ankle(0, len(commands_deg)), commands_deg, whole=False)


def run_stride(trial: AnkleBatch, commands_deg: np.ndarray, whole: bool = True) -> np.ndarray:
    """Step the ankles of `trial` (copies of one ankle, so they share the stride's gait)
    through the current stride (or only up to the end of the window), one command row each;
    their RMSE over 10-55 % (a walk's stride: over its mode's window, envs.metrics)."""
    n, steps = commands_deg.shape
    lo, hi = mode_window_pct(int(trial.stride_label[0]), float(trial.current_stance_pct[0]))
    pct = trial.gait_pct[0, :steps]
    ref = trial.theta_ref_deg[0, :steps]
    window = (pct >= lo) & (pct <= hi)
    sq = np.zeros(n)
    last = int(np.flatnonzero(window)[-1]) + 1 if window.any() else 0
    for t in range(steps if whole else last):
        if window[t]:  # theta before step t, as `ankle simulate` records it
            sq += (np.degrees(trial.state[:, S_THETA]) - ref[t]) ** 2
        trial.step(commands_deg[:, t])
    return np.sqrt(sq / max(int(window.sum()), 1))


def plan_costs(start: AnkleBatch, plans_deg: list[np.ndarray], n_strides: int) -> np.ndarray:
    """RMSE over 10-55 % (plans, strides) of whole multi-stride command sequences, each on its
    own copy of the single ankle in `start` (left untouched)."""
    trial = start.clone_ankle(0, len(plans_deg))
    costs = np.zeros((len(plans_deg), n_strides))
    offset = 0
    for k in range(n_strides):
        steps = int(trial.steps_in_stride[0])
        costs[:, k] = run_stride(trial, np.stack([p[offset : offset + steps] for p in plans_deg]))
        offset += steps
    return costs


def project_to_knots(
    commands_deg: np.ndarray, knot_pct: np.ndarray, gait_pct: np.ndarray, low: float, high: float
) -> np.ndarray:
    """The knot values whose linear interpolation is closest (least squares, up to the last
    knot) to a command sequence, within the servo's travel."""
    basis = knots_to_commands(np.eye(len(knot_pct)), knot_pct, gait_pct).T  # (steps, knots)
    use = gait_pct <= knot_pct[-1]
    knots, *_ = np.linalg.lstsq(basis[use], commands_deg[use], rcond=None)
    return np.clip(knots, low, high)


def with_tail(commands_deg: np.ndarray, tail: np.ndarray, schedule_deg: np.ndarray | None) -> np.ndarray:
    """Commands (one sequence or a row per candidate) that follow the schedule where `tail`."""
    return np.where(tail, schedule_deg, commands_deg) if tail.any() else commands_deg


def baseline_commands(
    start: AnkleBatch, baselines: list[Controller], n_strides: int
) -> list[list[np.ndarray]]:
    """Per stride, each baseline's commands (deg) when it drives a copy of the single ankle in
    `start` for n_strides strides (the copy meets the same gait, so the same stride lengths)."""
    per_stride: list[list[np.ndarray]] = [[] for _ in range(n_strides)]
    for controller in baselines:
        run = run_strides(start.clone_ankle(0, 1), controller, n_strides)[0]
        commands = run.column("servo_cmd_deg")
        for k in range(n_strides):
            per_stride[k].append(commands[run.stride == k])
    return per_stride


def initial_population(
    size: int, bounds: np.ndarray, seeds_deg: np.ndarray, restart: int
) -> np.ndarray:
    """A Latin-hypercube population over the bounds (what scipy draws by default) whose first
    rows are the baselines' projected knots."""
    sample = qmc.LatinHypercube(d=len(bounds), seed=restart).random(max(size, len(seeds_deg) + 5))
    population = qmc.scale(sample, bounds[:, 0], bounds[:, 1])
    population[: len(seeds_deg)] = seeds_deg
    return population


ALTERNATIVES = 2  # starts of the next stride the lookahead plans it from, besides the last pass's


def pair_costs(start: AnkleBatch, commands_deg: np.ndarray, next_deg: list[np.ndarray]) -> np.ndarray:
    """Mean RMSE over 10-55 % of the current stride and the next, for each candidate command
    sequence of the current stride, the next stride driven by whichever of the sequences in
    `next_deg` does best after it; `start` is left untouched."""
    n = len(commands_deg)
    trial = start.clone_ankle(0, n * len(next_deg))
    now = run_stride(trial, np.tile(commands_deg, (len(next_deg), 1)))[:n]
    then = run_stride(trial, np.repeat(np.stack(next_deg), n, axis=0), whole=False)
    return 0.5 * (now + then.reshape(len(next_deg), n).min(axis=0))


def stride_after(
    start: AnkleBatch, commands_deg: np.ndarray, cfg: OracleConfig, references: list[np.ndarray],
    scheduled: list[np.ndarray],
) -> np.ndarray:
    """The next stride's greedy plan from where `commands_deg` leave the single ankle in
    `start` at the end of its current stride (`start` is left untouched)."""
    trial = start.clone_ankle(0, 1)
    for t in range(len(commands_deg)):
        trial.step(commands_deg[t : t + 1])
    return plan_strides(trial, 1, cfg, [references], scheduled)[0][0]


def plan_strides(
    start: AnkleBatch, n_strides: int, cfg: OracleConfig, references: list[list[np.ndarray]],
    scheduled: list[np.ndarray], continuation: list[np.ndarray] | None = None,
) -> tuple[list[np.ndarray], list[float], list[float], list[tuple]]:
    """One pass over the strides of the single ankle in `start` (advanced through them): per
    stride the commands, their RMSE, the restarts' spread and the tail (`with_tail`'s mask and
    schedule). Without `continuation` each stride minimises its own window; with it (a plan
    of every stride), each stride but the last minimises its window and the next one's, the
    next driven by `continuation` or by the next stride's plan from where the best other
    baseline leaves this one, whichever does better; `continuation`'s own commands for the
    stride stand as a candidate. Long on purpose: the loop body is one stride's search, whose
    cost closures share that stride's tail, window and lookahead (the search's pieces are the
    functions above)."""
    servo = start.cfg.servo
    knot_pct = np.arange(0.0, cfg.last_knot_pct + 1e-9, cfg.knot_spacing_pct)
    bounds = np.array([(servo.min_deg, servo.max_deg)] * len(knot_pct))
    planned, best_rmse, spread, tails = [], [], [], []
    for k in range(n_strides):
        steps = int(start.steps_in_stride[0])
        pct = start.gait_pct[0, :steps]
        tail = (pct > knot_pct[-1] if cfg.tail == "schedule" else np.zeros(steps, dtype=bool),
                scheduled[k] if scheduled else None)
        tails.append(tail)
        exact = [with_tail(np.asarray(c, dtype=float)[None], *tail)[0] for c in references[k]]
        ahead = None
        if continuation is not None and k + 1 < n_strides:
            # the next stride as the last pass planned it, and as planned from where each of
            # the ALTERNATIVES best baselines leaves this one: a plan made for one state can be
            # poor from another
            ahead = [continuation[k + 1]]
            if exact:
                order = np.argsort(stride_costs(start, np.stack(exact)))[:ALTERNATIVES]
                then = scheduled[k + 1 : k + 2]
                ahead += [stride_after(start, exact[j], cfg, references[k + 1], then) for j in order]

        def constrained(commands: np.ndarray, tail: tuple = tail) -> np.ndarray:  # (candidates, steps)
            return with_tail(commands, *tail)

        def penalised(commands: np.ndarray, k: int = k, ahead: list | None = ahead) -> np.ndarray:
            costs = stride_costs(start, commands) if ahead is None else pair_costs(start, commands, ahead)
            if cfg.schedule_weight:
                costs = costs + cfg.schedule_weight * np.abs(commands - scheduled[k]).mean(axis=-1)
            return costs

        def cost(x: np.ndarray, pct: np.ndarray = pct) -> np.ndarray:  # x: (knots, candidates)
            return penalised(constrained(knots_to_commands(np.atleast_2d(x.T), knot_pct, pct)))

        if continuation is not None:
            exact.append(continuation[k])
        if ahead is not None:  # each sequence up to the window's end, another's after it
            _, window_end = mode_window_pct(int(start.stride_label[0]), float(start.current_stance_pct[0]))
            inside = pct <= window_end
            exact += [np.where(inside, a, b) for a in list(exact) for b in list(exact) if a is not b]
        seeds = np.array([project_to_knots(c, knot_pct, pct, servo.min_deg, servo.max_deg) for c in exact])
        size = cfg.population_per_knot * len(knot_pct)
        results = [
            differential_evolution(
                cost, bounds, maxiter=cfg.generations, seed=restart, vectorized=True,
                updating="deferred", polish=cfg.polish, tol=1e-4,
                init=initial_population(size, bounds, seeds.reshape(-1, len(knot_pct)), restart),
            )
            for restart in range(cfg.restarts)
        ]
        best = min(results, key=lambda r: r.fun)
        commands, score = constrained(knots_to_commands(best.x[None, :], knot_pct, pct))[0], best.fun
        if exact:  # a baseline's own sequence, when no knot sequence beats it
            exact_costs = penalised(np.stack(exact))
            j = int(np.argmin(exact_costs))
            if exact_costs[j] < score:
                commands, score = exact[j], exact_costs[j]
        # the score is the stride's RMSE itself unless the tie-break or the lookahead added to it
        plain = not cfg.schedule_weight and ahead is None
        best_rmse.append(float(score if plain else stride_costs(start, commands[None])[0]))
        spread.append(float(max(r.fun for r in results) - min(r.fun for r in results)))
        planned.append(commands)
        for t in range(steps):
            start.step(commands[t : t + 1])
    return planned, best_rmse, spread, tails


def plan_ankle(
    start: AnkleBatch, n_strides: int, cfg: OracleConfig, report: PlanReport,
    baselines: list[Controller] | None = None, schedule: Controller | None = None,
) -> np.ndarray:
    """Optimal commands (deg) for every control step of n_strides strides of the single ankle
    in `start` (advanced through them as it goes), stride by stride; never worse over the run
    than any baseline's whole command sequence.

    Stride by stride, a baseline's own commands replace the optimiser's answer when they are
    better from the same state. Greedy strides can still leave the next stride a worse start
    than another plan does (the command after the stance window shapes the next heel strike):
    each of `cfg.lookahead_passes` further passes plans each stride for its window and the next
    one's (`plan_strides`), and at the end the passes' plans and each baseline's whole run stand
    against each other, judged by the mean over strides as `ankle compare` judges a seed.
    `schedule` (feedforward:sensed) is needed for `cfg.tail == "schedule"` and
    `cfg.schedule_weight`; every candidate, a baseline's too, then follows it after the last
    knot."""
    origin = start.clone_ankle(0, 1)
    references = baseline_commands(start, baselines or [], n_strides)
    if (cfg.tail == "schedule" or cfg.schedule_weight) and schedule is None:
        raise ValueError("controllers.oracle: tail 'schedule' and schedule_weight need the schedule")
    scheduled = [s[0] for s in baseline_commands(start, [schedule], n_strides)] if schedule else []
    passes = cfg.lookahead_passes if n_strides > 1 else 0
    copies = [start.clone_ankle(0, 1) for _ in range(passes)]
    planned, best_rmse, spread, tails = plan_strides(start, n_strides, cfg, references, scheduled)
    runs = [np.concatenate(planned)]
    for copy in copies:
        planned, _, spread, _ = plan_strides(copy, n_strides, cfg, references, scheduled, planned)
        runs.append(np.concatenate(planned))
    runs += [
        np.concatenate([with_tail(stride[j], *tail) for stride, tail in zip(references, tails)])
        for j in range(len(baselines or []))
    ]
    if len(runs) > 1:
        costs = plan_costs(origin, runs, n_strides)
        j = int(np.argmin(costs.mean(axis=1)))
        runs[0], best_rmse = runs[j], costs[j].tolist()
    report.best_rmse_deg.append(best_rmse)
    report.restart_spread_deg.append(spread)
    return runs[0]


class OracleController(Controller):
    """Plans on copies of the simulator before the run, then replays the plan; `baselines`
    seed the search (see the module docstring)."""

    name = "oracle"

    def __init__(
        self, cfg: OracleConfig, baselines: list[Controller] | None = None, schedule: Controller | None = None
    ) -> None:
        self.cfg = cfg
        self.baselines = baselines or []
        self.schedule = schedule
        self.report = PlanReport()
        self.plans: list[np.ndarray] = []

    def plan(self, batch: AnkleBatch, n_strides: int) -> None:
        self.report = PlanReport()
        self.plans = [
            plan_ankle(
                batch.clone_ankle(i, 1), n_strides, self.cfg, self.report, self.baselines, self.schedule
            )
            for i in range(batch.n_envs)
        ]
        self.step = 0

    def act(self, reading: ControllerInput) -> np.ndarray:
        if not self.plans:
            raise RuntimeError("oracle: plan() must run before act() (run_strides calls it)")
        t = self.step
        self.step += 1
        # past its plan (a longer run than planned) an ankle holds its last command
        return np.array([p[min(t, len(p) - 1)] for p in self.plans])
