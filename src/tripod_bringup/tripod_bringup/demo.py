"""`tripod-demo` / `make demo`: the project's main job.

Until the controllers and the recorder exist, it simulates the standing robot under a joint PD
hold and prints what it does once per simulated second.
"""
from __future__ import annotations

import argparse

import numpy as np

from tripod_description import RobotModel, support_margin
from tripod_sim.plant import Plant

KP_NM_PER_RAD = 300.0
KD_NMS_PER_RAD = 5.0


def stand(duration_s: float) -> int:
    robot = RobotModel.load()
    plant = Plant(robot)
    q0 = robot.stance_q()
    steps_per_s = round(1.0 / plant.control_period_s)
    print(f"tripod: {robot.total_mass:.2f} kg, standing under a joint PD hold for {duration_s:g} s")
    print(f"{'t [s]':>6} {'base z [mm]':>12} {'CoM margin [mm]':>16} feet in contact")
    for k in range(round(duration_s * steps_per_s) + 1):
        if k % steps_per_s == 0:
            margin = support_margin(robot.com(plant.data), robot.contact_points(plant.data))
            print(f"{plant.t_s:6.2f} {1e3 * plant.q[2]:12.2f} {1e3 * margin:16.1f} "
                  f"{sum(plant.feet_in_contact())}/3")
        tau = KP_NM_PER_RAD * (q0[6:] - plant.q[6:]) - KD_NMS_PER_RAD * plant.qd[6:]
        diverged = plant.step(tau)
        if diverged:
            print(f"plant diverged at t = {plant.t_s:.3f} s: {diverged}")
            return 1
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=5.0, help="simulated seconds (default 5)")
    args = p.parse_args(argv)
    if not (np.isfinite(args.duration) and args.duration > 0):
        p.error(f"--duration must be a positive number of seconds, got {args.duration}")
    return stand(args.duration)


if __name__ == "__main__":
    raise SystemExit(main())
