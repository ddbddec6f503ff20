"""Controllers by their command-line names: the one place that knows every kind.

`make_controller` builds one from its name (`ankle simulate --controller`, `ankle compare
--controllers`, `ankle deploy --controller`, the training baseline). It sits apart from
`agents/controllers.py` so that the base classes import nothing of the oracle or the policy,
which themselves build on them.
"""

from __future__ import annotations

from agents.controllers import (
    Controller,
    FeedforwardController,
    FixedController,
    RuleBasedController,
)
from agents.project_config import ProjectConfig
from envs.damper import Damper

CONTROLLER_NAMES = (
    "feedforward", "feedforward:sensed", "rule-based", "mode-aware", "fixed:DEG", "oracle",
    "policy:BUNDLE_DIR",
)
# Controllers that cannot run on the prototype, and why (`ankle deploy` refuses them with this).
_CLOCK = (
    "reads the simulator's true gait clock (the prototype has none); "
    "deploy feedforward:sensed, which estimates the phase from the sensed forces"
)
NOT_DEPLOYABLE = {
    "oracle": "plans each stride on the simulator's future, which the prototype does not have",
    "feedforward": _CLOCK,
    "feedforward:clock": _CLOCK,
}


def is_deployable_baseline(spec: str) -> bool:
    """Whether a controller is a baseline the prototype can run (no policy, no knowledge it
    lacks): what `ankle compare` picks its best deployable baseline among."""
    return spec not in NOT_DEPLOYABLE and spec.partition(":")[0] != "policy"


def make_controller(spec: str, cfg: ProjectConfig) -> Controller:
    """A controller from its command-line name; unknown names list the valid ones."""
    damper = Damper(cfg.damper, cfg.servo)
    c = cfg.controllers
    name, _, arg = spec.partition(":")
    if name == "feedforward" and arg in ("", "clock", "sensed"):
        return FeedforwardController(damper, c.feedforward, arg or "clock", c.phase_estimate)
    if name == "rule-based" and not arg:
        return RuleBasedController(damper, c.rule_based, cfg.sensing.stance)
    if name == "mode-aware" and not arg:
        from agents.mode_aware import ModeAwareController

        return ModeAwareController(damper, c.mode_aware, cfg.sensing.stance, c.phase_estimate)
    if name == "fixed":
        try:
            angle = float(arg)
        except ValueError:
            raise ValueError(f"controller {spec!r}: fixed needs an angle, e.g. fixed:135") from None
        return FixedController(damper, angle)
    if name == "oracle" and not arg:
        from agents.oracle import OracleController

        needs_schedule = c.oracle.tail == "schedule" or c.oracle.schedule_weight > 0
        schedule = make_controller("feedforward:sensed", cfg) if needs_schedule else None
        baselines = [make_controller(s, cfg) for s in c.oracle.seed_controllers]
        return OracleController(c.oracle, baselines, schedule)
    if name == "policy" and arg:
        from agents.policy import PolicyController

        return PolicyController.load(arg, cfg)
    raise ValueError(f"unknown controller {spec!r}; valid: {', '.join(CONTROLLER_NAMES)}")
