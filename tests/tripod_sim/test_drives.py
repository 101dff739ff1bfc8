"""The simulated drives' command watchdog (tripod_sim.drives, issue 25), without ROS.

The simulation is driven through its own protocol (`Stepping`) as sim_node drives it in a
free run: a period either answered (the command answering its measurement arrives: PREPARE,
stepped with it) or not (the tick steps on the held command). Every expectation counts
periods of sim time.
"""
from dataclasses import replace

import numpy as np
import pytest

from tripod_controller.controller import make_controller
from tripod_controller.inverse_dynamics import ConstrainedInverseDynamics
from tripod_description import ACTUATED, NQ, RobotModel, support_margin
from tripod_loop.metrics import com_path, contact_points, foot_slip
from tripod_scenario import ScenarioConfig, SensorSpec
from tripod_sim.drives import CommandWatchdog, DrivesConfig, stance_gravity_torque
from tripod_sim.simulation import Action, SimConfig, Simulation

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

PERIOD_S = 0.002
TIMEOUT_PERIODS = 5  # DrivesConfig().command_timeout_s = 0.01 s at 500 Hz


@pytest.mark.parametrize("mass_scale", [1.0, 1.3])
def test_gravity_compensation_is_the_inverse_dynamics_at_rest(mass_scale):
    """τ_g equals the controller's constrained inverse dynamics for q̈* = 0 at q̇ = 0: both
    solve the same statics with the least tangential foot force, so the hold's feedforward
    is what the laws command for a robot at rest (the hold ends with the law's own jump)."""
    robot = RobotModel.load(mass_scale=mass_scale)
    data = robot.make_data()
    inverse_dynamics = ConstrainedInverseDynamics(robot)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = robot.stance_q()
        q[:6] += rng.normal(0.0, [0.01, 0.01, 0.005, 0.03, 0.03, 0.1])
        q[ACTUATED] += rng.normal(0.0, 0.05, 12)
        tau_id = inverse_dynamics.compute(robot.terms(data, q, np.zeros(NQ), geometry=False),
                                          np.zeros(NQ)).tau_unsaturated
        tau_g = stance_gravity_torque(robot, data, q)
        # two factorizations of the same 18 x 21 statics: agree to rounding (torques ~4 N m)
        np.testing.assert_allclose(tau_g, tau_id, rtol=0, atol=1e-10)
        assert np.abs(tau_g).max() > 1.0  # it carries the weight: not a zero torque


def test_config_refuses_a_timeout_that_is_not_positive():
    with pytest.raises(ValueError, match="command_timeout_s must be a finite number > 0"):
        DrivesConfig(command_timeout_s=0.0)
    with pytest.raises(ValueError, match="hold_kp_nm_rad"):
        DrivesConfig(hold_kp_nm_rad=float("nan"))


class FreeRun:
    """A free-run Simulation stepped as sim_node steps it, with ID on the true state as the
    controller (the watchdog judges commands by their stamps, whatever the law)."""

    def __init__(self, *, lock_step=False, drives=None, scenario=None):
        scenario = scenario or ScenarioConfig()
        self.sim = Simulation(SimConfig(lock_step=lock_step), SensorSpec(), scenario, drives)
        self.robot = RobotModel.load(mass_scale=scenario.nominal_mass_scale)
        self.ctrl = make_controller("id", self.robot, scenario)
        self.q, self.tau = [], []   # true state at each period's start, torque applied in it
        self.commands = []          # the command of each answered period (None: unanswered)

    def answered(self, *, stamp_s=None):
        """The controller answers the measurement of this period (or, with ``stamp_s``, an
        older one, as a controller catching up does): the period is stepped with it."""
        sim = self.sim
        t = sim.t_s
        sim.stepping.sent(t, wall_s=0.0)
        tau = self.ctrl.compute(t, sim.plant.q, sim.plant.qd).tau
        if stamp_s is None:
            assert sim.stepping.command(t, sim_t_s=t, wall_s=0.0) is Action.PREPARE
            self._step(tau)
        else:
            assert sim.stepping.command(stamp_s, sim_t_s=t, wall_s=0.0) is Action.HOLD
            sim.command = tau.copy()  # what sim_node does on HOLD; the tick steps with it
            assert sim.stepping.tick(0.0) is Action.STEP_HELD
            self._step(None)
        self.commands[-1] = tau
        return tau

    def unanswered(self):
        sim = self.sim
        sim.stepping.sent(sim.t_s, wall_s=0.0)
        assert sim.stepping.tick(0.0) is Action.STEP_HELD
        self._step(None)

    def _step(self, tau):
        self.q.append(self.sim.plant.q)
        assert self.sim.step(tau) == ""
        self.tau.append(self.sim.plant.applied_torque())
        self.commands.append(None)


def test_after_the_timeout_the_drives_hold_the_stance_and_a_fresh_command_ends_it():
    """Mid-run (the load on, a side of the square driven), the controller stops for 2 s of sim
    time: the last command is held for the timeout's 5 periods exactly, then the drives hold
    the stance by their law, which keeps the robot on its feet, counted as one timeout and
    1000 - 5 periods held; the first fresh command is applied as it came."""
    run = FreeRun()
    sim, drives = run.sim, run.sim.drives
    while sim.t_s < 1.6 - 1e-9:
        last = run.answered()
    k_stop = len(run.tau)
    stall = int(round(2.0 / PERIOD_S))
    for _ in range(stall):
        run.unanswered()
        if len(run.tau) - k_stop == TIMEOUT_PERIODS:
            assert not drives.holding and drives.command_timeouts == 0
    assert drives.holding and drives.command_timeouts == 1
    assert drives.hold_periods == stall - TIMEOUT_PERIODS
    assert drives.hold_s == pytest.approx((stall - TIMEOUT_PERIODS) * PERIOD_S)
    assert drives.hold_started_s == pytest.approx(1.6 + TIMEOUT_PERIODS * PERIOD_S)
    first = run.answered()
    for _ in range(100):
        run.answered()
    assert not drives.holding and drives.command_timeouts == 1
    tau = np.array(run.tau)
    # the zero-order hold of the last command for the timeout (5 periods), exactly
    for k in range(k_stop, k_stop + TIMEOUT_PERIODS):
        np.testing.assert_array_equal(tau[k], last)
    # then the hold law, written out here: τ_g at the stance where it began + PD on the joints
    cfg, robot = drives.cfg, run.robot
    k_hold = k_stop + TIMEOUT_PERIODS
    q = np.array(run.q)
    q_star = q[k_hold]
    tau_g = stance_gravity_torque(robot, robot.make_data(), q_star)
    qd = None
    for k in (k_hold, k_hold + 1, k_hold + 500, k_stop + stall - 1):
        qd = (q[k + 1] - q[k - 1]) / (2 * PERIOD_S)  # (the plant's rate, from the path)
        expected = np.clip(tau_g + cfg.hold_kp_nm_rad * (q_star[ACTUATED] - q[k][ACTUATED])
                           - cfg.hold_kd_nms_rad * qd[ACTUATED],
                           -robot.torque_limits, robot.torque_limits)
        # the rate from the path differs from the plant's by O(T²) q⃛: 0.1 rad/s x K_d 0.5
        np.testing.assert_allclose(tau[k], expected, atol=0.1)
    # the first fresh command ends the hold: applied exactly (within the motor limits)
    np.testing.assert_array_equal(tau[k_stop + stall], first)
    # the robot stood through the hold: CoM well inside the feet, no foot slipping
    held = q[k_hold:k_stop + stall]
    margin = [support_margin(c, p) for c, p in zip(com_path(robot, held),
                                                  contact_points(robot, held))]
    assert min(margin) > 0.05, f"CoM margin {min(margin) * 1e3:.1f} mm"  # measured ~97 mm
    slip = foot_slip(robot, held)
    assert slip.max() < 3e-3, f"a foot slipped {slip.max() * 1e3:.2f} mm"  # measured 0.6 mm


def test_a_command_older_than_the_timeout_does_not_end_the_hold():
    """A controller back from a stall answers its queued, old estimates first: those answers
    are not fresh (their measurements are older than the timeout) and the hold goes on; the
    first answer to a recent measurement ends it."""
    run = FreeRun()
    sim, drives = run.sim, run.sim.drives
    for _ in range(20):
        run.answered()
    for _ in range(30):
        run.unanswered()
    assert drives.holding
    t = sim.t_s
    run.answered(stamp_s=t - (TIMEOUT_PERIODS + 1) * PERIOD_S)  # 6 periods old
    assert drives.holding and drives.command_timeouts == 1
    tau = run.answered(stamp_s=t + PERIOD_S - TIMEOUT_PERIODS * PERIOD_S)  # 5 periods old
    assert not drives.holding
    np.testing.assert_array_equal(run.tau[-1], tau)
    for _ in range(TIMEOUT_PERIODS + 1):  # a second stall: a second episode
        run.unanswered()
    assert drives.holding and drives.command_timeouts == 2


def test_lock_step_holds_the_last_command_as_before():
    """In lock-step the simulator waits for its command; a period stepped on the held command
    (a lock-step timeout) applies that command, however old: no watchdog."""
    run = FreeRun(lock_step=True)
    sim = run.sim
    sim.stepping.sent(0.0, wall_s=0.0)
    tau = run.ctrl.compute(0.0, sim.plant.q, sim.plant.qd).tau
    assert sim.stepping.command(0.0, sim_t_s=0.0, wall_s=0.0) is Action.STEP
    sim.step(tau)
    for _ in range(3 * TIMEOUT_PERIODS):
        sim.step(None)
        np.testing.assert_array_equal(sim.plant.applied_torque(), tau)
    assert not sim.drives.enabled and sim.drives.command_timeouts == 0


def test_reset_clears_the_counts_and_the_hold():
    run = FreeRun()
    run.answered()
    for _ in range(TIMEOUT_PERIODS + 3):
        run.unanswered()
    drives = run.sim.drives
    assert (drives.holding, drives.command_timeouts, drives.hold_periods) == (True, 1, 3)
    run.sim.reset()
    assert (drives.holding, drives.command_timeouts, drives.hold_periods) == (False, 0, 0)


def test_before_any_command_the_drives_hold():
    """A free run stepped before any command came (no stamp to judge) holds the stance
    rather than apply the zero torque it starts with (sim_node never steps before the
    first command: this is the core's own rule)."""
    drives = CommandWatchdog(RobotModel.load(), DrivesConfig(), period_s=PERIOD_S)
    robot = drives.robot
    q = robot.stance_q()
    tau = drives.torque(0.0, np.zeros(12), None, q, np.zeros(NQ))
    assert drives.holding
    np.testing.assert_allclose(tau, stance_gravity_torque(robot, robot.make_data(), q))


def test_the_hold_uses_the_nominal_model():
    """With a model mismatch the drives compensate the nominal model's gravity (they know no
    other), the plant's own masses being unknown to them."""
    scenario = replace(ScenarioConfig(), nominal_mass_scale=1.2)
    run = FreeRun(scenario=scenario)
    assert run.sim.drives.robot.mass_scale == 1.2 and run.sim.robot.mass_scale == 1.0
