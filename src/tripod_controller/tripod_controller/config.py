"""controller_node's own parameters (DESIGN.md sections 6, 8), validated without ROS."""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from tripod_common.params import (
    ROS_BUILTIN_PARAMETERS,
    ParameterError,
    build_sections,
    defaults_as_parameters,
    finite_positive,
)
from tripod_controller.laws import CONFIGS, CONTROLLERS, make_law
from tripod_controller.safe_hold import SAFE_MODES
from tripod_scenario import ScenarioConfig


@dataclass(frozen=True)
class ControllerNodeConfig:
    """controller_node parameters besides the law's gains (which depend on ``controller``)."""

    controller: str = "dhsmc"           # dhsmc | ismc | id
    stale_timeout_s: float = 0.01       # sim time without a fresh estimate: 5 periods at 500 Hz
    # Fresh estimates in a row before the law takes over again from the hold (supervisor.py).
    # 25 = 50 ms at 500 Hz: longer than the law's error time constant 1/Λ = 40 ms, five
    # timeouts, so a stream that lapses more often than once per 60 ms (timeout + 50 ms)
    # keeps the hold, and a hold/resume cycle takes at least 30 periods; issue 24's overloaded
    # loop switched every 2 to 5. The hold keeps the robot standing on its plan meanwhile
    # (a 2 s outage keeps its footing, tests/test_faults_timing.py).
    resume_after_estimates: int = 25
    # Commands over which the step from the hold's torque to the law's is faded out on a
    # resume (supervisor.ResumeBlend; 0: none)
    resume_blend_periods: int = 10
    safe_mode: str = "stance_hold"      # stance_hold | damping (τ = -D q̇) | zero_torque
    safe_kp_nm_rad: float = 30.0        # stance_hold: joint stiffness about the held angles
    safe_kd_nms_rad: float = 0.5        # stance_hold: joint damping
    safe_damping_nms: float = 1.0       # D of the damping hold (N m s/rad)
    compensate_delay: bool = True       # predict over the scenario's command delay

    def __post_init__(self):
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if self.safe_mode not in SAFE_MODES:
            raise ValueError(f"safe_mode must be one of {SAFE_MODES}, got {self.safe_mode!r}")
        for name in ("stale_timeout_s", "safe_damping_nms", "safe_kp_nm_rad", "safe_kd_nms_rad"):
            finite_positive(name, getattr(self, name))
        for name, least in (("resume_after_estimates", 1), ("resume_blend_periods", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < least:
                raise ValueError(f"{name} must be an integer >= {least}, got {v!r}")


def node_parameters(node: str, given: dict):
    """(ControllerNodeConfig, ScenarioConfig, the law) from a node's flat parameters: its own
    and ``scenario.*`` build the configs, every other name is a gain of the law (validated by
    its config). Raises ParameterError naming the node."""
    own = {k: v for k, v in given.items()
           if k.startswith("scenario.") or k in ControllerNodeConfig.__dataclass_fields__
           or k in ROS_BUILTIN_PARAMETERS}
    c = build_sections(node, SECTIONS, own)
    try:
        law = make_law(c[""].controller, {k: v for k, v in given.items() if k not in own} or None)
    except ValueError as exc:
        raise ParameterError(f"{node}: {exc}") from exc
    return c[""], c["scenario"], law


SECTIONS = {"": ControllerNodeConfig, "scenario": ScenarioConfig}


def law_gain_names(controller: str) -> frozenset[str]:
    """The gains of law ``controller`` (its config's fields): the parameters that change
    while the node runs (issue 30); everything else is fixed at start."""
    return frozenset(f.name for f in fields(CONFIGS[controller]))


def live_gains(controller: str) -> tuple[frozenset[str], str]:
    """(the parameters live in controller_node, what its refusals say is live): the gains
    of law ``controller``, taken at the next estimate."""
    gains = law_gain_names(controller)
    return gains, f"live: the {controller} gains {', '.join(sorted(gains))}"


def parameter_defaults(law) -> dict:
    """Every parameter of controller_node with its value as a ROS parameter: the defaults
    of its sections and the gains of ``law`` (18 floats each, ``q`` an integer), so that
    ``ros2 param list`` and Foxglove's Parameters panel show every one."""
    out = defaults_as_parameters(SECTIONS)
    for name in sorted(law_gain_names(law.name)):
        v = getattr(law.cfg, name)
        out[name] = [float(x) for x in v] if isinstance(v, np.ndarray) else int(v)
    return out
