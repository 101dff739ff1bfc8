"""Cost of every message of the control loop and of the simulator's period, old beside new.

Usage: .venv/bin/python bench/messages.py [--rounds 7] [--calls 2000] [--periods 600]
       [--baseline REV] [--no-node] [--domain-id N]

Issue 24 section 1. The old code is that of git revision REV (default
`baseline.BASELINE_REV`, the last commit before issue 24's work), imported beside the current
code in this one process (bench/baseline.py). Every figure is CPU time (time.thread_time) per
call; the rounds alternate old and new, and the median round is printed, so that the load of
a shared machine moves both alike.

- encode: each loop message from the values its node has, checks included. Old: /imu and
  /base_pose filled into the preallocated message and serialized by rclpy (what
  ``Publisher.publish`` did with the object), /clock a Clock object serialized, the
  JointStates (/joint_states, the controller's command, the estimator's state) the old
  ``JointStateOut.cdr``. New: the bytes the nodes publish.
- decode with validation: each ``*_from_cdr`` on the bytes a node receives; and what the
  estimator takes (old: the decode and its np.concatenate; new: the ``*_measurement_from_cdr``
  vectors).
- Simulation.step and Simulation.sample: the old and the new Simulation side by side, period
  by period, under the same torques (a PD hold of the stance, through the scenario's shock
  and load), every sample and state checked equal bit for bit.
- sim_node per period: its command callback (``_on_command``: the command's bytes in, the
  period stepped, sampled, converted and published; lock-step), an old and a new node in one
  Context, each in a namespace of its own with a subscriber on every loop topic (and, as a
  recorder, on /ground_truth/state and /disturbance: the second table); the CPU beyond its
  Simulation.step + sample.

Sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and its own ROS_DOMAIN_ID for the node rows.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/baseline.py, domains.py
from baseline import BASELINE_REV, load_baseline  # noqa: E402
from domains import bench_domain_id  # noqa: E402

# issue 24's targets on this machine (us)
TARGETS = {"encode": 10.0, "decode": 15.0, "step+sample": 100.0, "node": 100.0}


def cpu_per_call(fn, calls: int) -> float:
    """us of thread CPU per call of fn() over ``calls`` calls."""
    tt = time.thread_time
    c0 = tt()
    for _ in range(calls):
        fn()
    return 1e6 * (tt() - c0) / calls


def alternate(pairs: dict, rounds: int, calls: int) -> dict:
    """{label: (old us, new us)}: the median over rounds, old and new alternating."""
    out = {}
    for label, (old, new) in pairs.items():
        old(), new()  # (first calls: caches, compiled code)
        a, b = [], []
        for r in range(rounds):
            for fn, acc in ((old, a), (new, b)) if r % 2 == 0 else ((new, b), (old, a)):
                acc.append(cpu_per_call(fn, calls))
        out[label] = (float(np.median(a)), float(np.median(b)))
    return out


# --- the messages ----------------------------------------------------------------------------
def message_pairs(old_conv) -> tuple[dict, dict]:
    """(encode pairs, decode pairs): {label: (old fn, new fn)} on realistic values."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu

    from tripod_msgs_py import cdr
    from tripod_msgs_py import conversions as conv
    from tripod_msgs_py.names import ACTUATED_JOINTS, COORDINATES
    from tripod_scenario import SensorSpec

    rng = np.random.default_rng(24)
    i, b = SensorSpec().imu, SensorSpec().base_pose
    imu_covs = dict(orientation_cov=np.eye(3) * i.orientation_std_rad ** 2,
                    angular_velocity_cov=np.eye(3) * i.gyro_std_rad_s ** 2,
                    linear_acceleration_cov=np.eye(3) * i.accel_std_m_s2 ** 2)
    pose_cov = np.diag([b.position_std_m ** 2] * 3 + [b.orientation_std_rad ** 2] * 3)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    imu_z = np.concatenate([q, rng.normal(size=3), [0.1, -0.2, 9.8]])
    pose_z = np.concatenate([[0.01, -0.02, 0.11], q])
    enc, tau, state = rng.normal(size=24), rng.normal(size=12), rng.normal(size=36)
    stamp = conv.s_to_stamp(1.234)

    outs = {}
    for name, c in (("old", old_conv), ("new", conv)):
        outs[name] = {"imu": c.ImuOut(**imu_covs), "pose": c.PoseOut(pose_cov),
                      "joints": c.JointStateOut(ACTUATED_JOINTS),
                      "command": c.JointStateOut(ACTUATED_JOINTS),
                      "state": c.JointStateOut(COORDINATES)}
    o, n = outs["old"], outs["new"]
    encode = {
        "/imu": (lambda: serialize_message(o["imu"].fill(stamp, imu_z[:4], imu_z[4:7],
                                                         imu_z[7:])),
                 lambda: n["imu"].cdr(stamp, imu_z[:4], imu_z[4:7], imu_z[7:])),
        "/base_pose": (lambda: serialize_message(o["pose"].fill(stamp, pose_z[:3],
                                                                pose_z[3:])),
                       lambda: n["pose"].cdr(stamp, pose_z[:3], pose_z[3:])),
        "/clock": (lambda: serialize_message(Clock(clock=stamp)),
                   lambda: conv.clock_to_cdr(stamp)),
        "/joint_states": (lambda: o["joints"].cdr(stamp, position=enc[:12], velocity=enc[12:],
                                                  effort=tau),
                          lambda: n["joints"].cdr(stamp, position=enc[:12], velocity=enc[12:],
                                                  effort=tau)),
        "/controller/effort_commands": (lambda: o["command"].cdr(stamp, effort=tau),
                                        lambda: n["command"].cdr(stamp, effort=tau)),
        "/estimator/state": (lambda: o["state"].cdr(stamp, position=state[:18],
                                                    velocity=state[18:]),
                             lambda: n["state"].cdr(stamp, position=state[:18],
                                                    velocity=state[18:])),
    }
    # the new bytes are the old messages (what the tests hold in full)
    assert deserialize_message(encode["/imu"][1](), Imu) == o["imu"].fill(
        stamp, imu_z[:4], imu_z[4:7], imu_z[7:])
    assert deserialize_message(encode["/base_pose"][1](), PoseWithCovarianceStamped) == \
        o["pose"].fill(stamp, pose_z[:3], pose_z[3:])
    data = {k: new() for k, (_, new) in encode.items()}

    def old_imu_z():
        s = old_conv.imu_from_cdr(data["/imu"])
        return s.t_s, np.concatenate([s.quat_wxyz, s.angular_velocity, s.linear_acceleration])

    def old_pose_z():
        s = old_conv.pose_from_cdr(data["/base_pose"])
        return s.t_s, np.concatenate([s.position, s.quat_wxyz])

    def old_enc_z():
        e = old_conv.encoders_from_cdr(data["/joint_states"])
        return e.t_s, np.concatenate([e.position, e.velocity]), e.effort

    old_cdr = sys.modules[old_conv.__name__.rsplit(".", 1)[0] + ".cdr"]
    decode = {
        "/imu imu_from_cdr": (lambda: old_conv.imu_from_cdr(data["/imu"]),
                              lambda: conv.imu_from_cdr(data["/imu"])),
        "/imu as the estimator's z[10]": (old_imu_z,
                                          lambda: conv.imu_measurement_from_cdr(data["/imu"])),
        "/base_pose pose_from_cdr": (lambda: old_conv.pose_from_cdr(data["/base_pose"]),
                                     lambda: conv.pose_from_cdr(data["/base_pose"])),
        "/base_pose as the estimator's z[7]": (
            old_pose_z, lambda: conv.pose_measurement_from_cdr(data["/base_pose"])),
        "/joint_states encoders_from_cdr": (
            lambda: old_conv.encoders_from_cdr(data["/joint_states"]),
            lambda: conv.encoders_from_cdr(data["/joint_states"])),
        "/joint_states as the estimator's z[24]": (
            old_enc_z, lambda: conv.encoder_measurement_from_cdr(data["/joint_states"])),
        "/controller/effort_commands effort_command_from_cdr": (
            lambda: old_conv.effort_command_from_cdr(data["/controller/effort_commands"]),
            lambda: conv.effort_command_from_cdr(data["/controller/effort_commands"])),
        "/estimator/state coordinates_from_cdr": (
            lambda: old_conv.coordinates_from_cdr(data["/estimator/state"]),
            lambda: conv.coordinates_from_cdr(data["/estimator/state"])),
        "a stamp: cdr_stamp_s": (lambda: old_cdr.cdr_stamp_s(data["/joint_states"]),
                                 lambda: cdr.cdr_stamp_s(data["/joint_states"])),
    }
    for label, (old, new) in decode.items():  # the same values
        if not _same(old(), new()):
            raise AssertionError(f"{label}: old and new read different values")
    return encode, decode


def _same(a, b) -> bool:
    """Equal results: floats, arrays bit for bit, tuples and dataclasses of them."""
    if hasattr(a, "__dataclass_fields__"):
        return all(_same(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return a.shape == b.shape and a.tobytes() == b.tobytes()
    return a == b


# --- Simulation.step and sample -----------------------------------------------------------------
def simulation_costs(old_sim, rounds: int, periods: int) -> dict:
    """{"step": (old, new), "sample": (old, new)} us per period (median round), the two
    Simulations stepped side by side and checked equal bit for bit."""
    from tripod_scenario import ScenarioConfig, SensorSpec
    from tripod_sim import simulation as new_sim
    # the shock and the load within the rounds' periods
    scenario = ScenarioConfig(shock_start_s=0.4, shock_end_s=0.6, load_start_s=0.8)
    sims = {"old": old_sim.Simulation(old_sim.SimConfig(seed=0), SensorSpec(), scenario),
            "new": new_sim.Simulation(new_sim.SimConfig(seed=0), SensorSpec(), scenario)}
    tt = time.thread_time
    q0 = sims["new"].plant.data.qpos[6:].copy()
    per = {(name, what): [] for name in sims for what in ("step", "sample")}
    for r in range(rounds + 1):  # (round 0: compiled code loaded, caches warm; not counted)
        for s in sims.values():
            s.reset()
        order = ("old", "new") if r % 2 == 0 else ("new", "old")
        cpu = {(name, what): 0.0 for name in sims for what in ("step", "sample")}
        for k in range(periods):
            m = {}
            for name in order:
                c0 = tt()
                m[name] = sims[name].sample()
                cpu[(name, "sample")] += tt() - c0
            p = sims["new"].plant.data
            tau = 20.0 * (q0 - p.qpos[6:]) - 0.5 * p.qvel[6:]
            for name in order:
                c0 = tt()
                sims[name].step(tau)
                cpu[(name, "step")] += tt() - c0
            for f in ("encoders", "imu", "base_pose"):
                x, y = getattr(m["old"], f), getattr(m["new"], f)
                if (x is None) != (y is None) or (x is not None and x.tobytes() != y.tobytes()):
                    raise AssertionError(f"period {k}: {f} differs between old and new")
        for f in ("qpos", "qvel", "qacc"):
            if getattr(sims["old"].plant.data, f).tobytes() != \
                    getattr(sims["new"].plant.data, f).tobytes():
                raise AssertionError(f"{f} differs between old and new")
        if r:
            for key, v in cpu.items():
                per[key].append(1e6 * v / periods)
    return {what: (float(np.median(per[("old", what)])), float(np.median(per[("new", what)])))
            for what in ("step", "sample")}


# --- sim_node -------------------------------------------------------------------------------------
def node_costs(old_node_module, rounds: int, periods: int, domain_id: int, *,
               recorded: bool) -> dict:
    """{"callback": (old, new), "step+sample": (old, new), "beyond": (old, new)} us per
    period of sim_node's command callback, lock-step (median round); ``recorded``: the
    listener takes /ground_truth/state and /disturbance too, as the recorder does."""
    import rclpy
    from rclpy.parameter import Parameter

    from tripod_msgs_py import conversions as conv
    from tripod_msgs_py import qos, topics
    from tripod_msgs_py.names import ACTUATED_JOINTS
    from tripod_sim import sim_node as new_node_module

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    tt = time.thread_time
    try:
        listener = rclpy.create_node("bench_messages_listener", context=ctx)
        nodes, core, namespaces = {}, {}, {}
        watched = (topics.IMU, topics.BASE_POSE, topics.JOINT_STATES, topics.CLOCK) + \
            ((topics.GROUND_TRUTH_STATE, topics.DISTURBANCE) if recorded else ())
        for name, module in (("old", old_node_module), ("new", new_node_module)):
            ns = f"/bench_messages_{name}{'_recorded' if recorded else ''}"
            rclpy.logging.set_logger_level(f"{ns[1:]}.sim_node",
                                           rclpy.logging.LoggingSeverity.WARN)
            # no re-send nor timeout while the other node is measured
            node = module.SimNode(context=ctx, namespace=ns, parameter_overrides=[
                Parameter("lock_step_resend_s", value=600.0),
                Parameter("lock_step_timeout_s", value=1200.0)])
            for topic in watched:
                listener.create_subscription(topics.topic_type(topic),
                                             topics.in_namespace(ns, topic), lambda m: None,
                                             qos.TOPIC_QOS[topic], raw=True)
            nodes[name], namespaces[name] = node, ns
            core[name] = [0.0]
            sim = node.sim
            for method in ("step", "sample"):
                fn = getattr(sim, method)

                def timed(*a, _fn=fn, _acc=core[name], **kw):
                    c0 = tt()
                    try:
                        return _fn(*a, **kw)
                    finally:
                        _acc[0] += tt() - c0
                setattr(sim, method, timed)
        deadline = time.monotonic() + 30.0
        # (by topic: the old and the new node may key their publishers differently)
        while any(pub.get_subscription_count() == 0 for name, n in nodes.items()
                  for pub in n._pub.values() if pub.topic_name in
                  {topics.in_namespace(namespaces[name], t) for t in watched}):
            if time.monotonic() > deadline:
                raise RuntimeError("the listener did not match every loop topic within 30 s")
            time.sleep(0.02)
        command = conv.JointStateOut(ACTUATED_JOINTS)
        per = {(n, w): [] for n in nodes for w in ("callback", "step+sample")}
        for r in range(rounds + 1):
            order = ("old", "new") if r % 2 == 0 else ("new", "old")
            for name in order:
                node, sim = nodes[name], nodes[name].sim
                q0 = sim.robot.stance_q()[6:]
                core[name][0], total = 0.0, 0.0
                for _ in range(periods):
                    p = sim.plant.data
                    data = command.cdr(conv.s_to_stamp(sim.t_s),
                                       effort=20.0 * (q0 - p.qpos[6:]) - 0.5 * p.qvel[6:])
                    c0 = tt()
                    node._on_command(data)
                    total += tt() - c0
                if r:
                    per[(name, "callback")].append(1e6 * total / periods)
                    per[(name, "step+sample")].append(1e6 * core[name][0] / periods)
        for n in nodes.values():
            n.destroy_node()
        listener.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    out = {w: (float(np.median(per[("old", w)])), float(np.median(per[("new", w)])))
           for w in ("callback", "step+sample")}
    beyond = {n: [c - s for c, s in zip(per[(n, "callback")], per[(n, "step+sample")])]
              for n in nodes}
    out["beyond step+sample"] = (float(np.median(beyond["old"])),
                                 float(np.median(beyond["new"])))
    return out


def print_rows(title: str, rows: dict, target: float, judged=None) -> None:
    """The rows old beside new; the ``judged`` ones (default: all) against ``target`` us."""
    print(f"\n{title} (target <= {target:g} us)")
    print(f"  {'':54s} {'old us':>8s} {'new us':>8s} {'new/old':>8s}")
    for label, (old, new) in rows.items():
        flag = "" if judged is not None and label not in judged else \
            ("  ok" if new <= target else "  OVER")
        print(f"  {label:54s} {old:8.2f} {new:8.2f} {new / old:8.2f}{flag}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7, help="alternating rounds (median printed)")
    ap.add_argument("--calls", type=int, default=2000, help="calls per round of each message")
    ap.add_argument("--periods", type=int, default=600, help="periods per round of the sim")
    ap.add_argument("--baseline", default=BASELINE_REV, help="git revision of the old code")
    ap.add_argument("--no-node", action="store_true", help="skip the sim_node rows")
    ap.add_argument("--domain-id", type=int, default=bench_domain_id())
    args = ap.parse_args(argv)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)

    load_baseline(args.baseline)
    import baseline_tripod_msgs_py.conversions as old_conv
    import baseline_tripod_sim.simulation as old_sim
    print(f"old: {args.baseline[:12]} (bench/baseline.py); new: this tree. CPU time "
          f"(thread_time) per call, median of {args.rounds} alternating rounds.")
    encode, decode = message_pairs(old_conv)
    print_rows("encode (values -> the bytes published)",
               alternate(encode, args.rounds, args.calls), TARGETS["encode"])
    print_rows("decode with validation (bytes received -> arrays)",
               alternate(decode, args.rounds, args.calls), TARGETS["decode"])
    sim = simulation_costs(old_sim, args.rounds, args.periods)
    sim["step + sample"] = tuple(a + b for a, b in zip(sim["step"], sim["sample"]))
    print_rows(f"Simulation per 2 ms period ({args.periods} periods a round, the same samples "
               "and states bit for bit)", sim, TARGETS["step+sample"], ("step + sample",))
    if not args.no_node:
        import baseline_tripod_sim.sim_node as old_node_module
        for recorded in (False, True):
            node = node_costs(old_node_module, args.rounds, args.periods, args.domain_id,
                              recorded=recorded)
            print_rows("sim_node's command callback per period, lock-step, " + (
                "recorded (/ground_truth/state and /disturbance subscribed too)" if recorded
                else "the loop's topics subscribed"), node, TARGETS["node"],
                ("beyond step+sample",))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
