"""Cost of /robot/markers (issue 13): per published MarkerArray, and per period when off.

Usage: .venv/bin/python bench/markers.py [--periods 1500] [--domain-id N]

Measured in this one run, beside a baseline of the same run: one control period of the plant
(Simulation.step: two 1 ms MuJoCo steps). ``marker_cost()`` returns the figures and
``print_marker_cost()`` prints them, so bench/pipeline.py can call it too.

- per MarkerArray: ``RobotMarkers.to_cdr`` (kinematics of the state, the poses written into
  the bytes: what the nodes publish) and ``publish`` of those bytes on a real rclpy publisher
  with nobody subscribed; beside them the rclpy-message path, ``to_msg`` (the 32 markers
  refilled) and its ``publish`` (serialization); timed separately with perf_counter.
- per period, in a real in-process sim_node (its own Context and domain):
  ``SimRunner.advance`` (step, sample, convert and publish everything due) with
  markers.rate_hz 0, and with 30 and a subscriber (as a recorder or tripod-view would be);
  with 0 the node's only marker work is the ``is None`` test, timed on its own.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/domains.py
from domains import bench_domain_id  # noqa: E402

RATE_HZ = 30.0


def _ms(samples) -> dict:
    a = np.asarray(samples) * 1e3
    return {"mean": float(a.mean()), "p50": float(np.percentile(a, 50)),
            "p99": float(np.percentile(a, 99)), "n": int(a.size)}


def _sim_node(ctx, rate_hz: float, namespace: str):
    from rclpy.parameter import Parameter

    from tripod_sim.sim_node import SimNode
    # each simulator in a namespace of its own: the graph may still show the one before
    return SimNode(context=ctx, namespace=namespace, parameter_overrides=[
        Parameter("markers.rate_hz", value=float(rate_hz)),
        Parameter("disturbance_enabled", value=False)])


def _period_costs(node, periods: int) -> list[float]:
    tau = np.zeros(12)
    out = []
    for _ in range(periods):
        t0 = time.perf_counter()
        node.runner.advance(tau)
        out.append(time.perf_counter() - t0)
    return out


def marker_cost(periods: int = 1500, *, domain_id: int | None = None) -> dict:
    """All figures in ms: baseline (Simulation.step), to_msg, publish, and the sim_node period
    with markers off and on; ``off_check_ns`` the per-period cost of markers off."""
    import rclpy
    from visualization_msgs.msg import MarkerArray

    from tripod_msgs_py import qos, topics
    from tripod_msgs_py.markers import MarkersConfig, truth_markers
    from tripod_scenario import SensorSpec
    from tripod_scenario.scenario import ScenarioConfig
    from tripod_sim.simulation import SimConfig, Simulation

    sim = Simulation(SimConfig(), SensorSpec(), ScenarioConfig())
    tau = np.zeros(12)
    step = []
    for _ in range(periods):
        t0 = time.perf_counter()
        sim.step(tau)
        step.append(time.perf_counter() - t0)

    domain = domain_id if domain_id is not None else bench_domain_id()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = rclpy.create_node("bench_markers", context=ctx)
        pub = node.create_publisher(MarkerArray, topics.ROBOT_MARKERS, qos.MARKERS_QOS)
        markers = truth_markers(sim.robot, MarkersConfig(rate_hz=RATE_HZ),
                                square_xy=ScenarioConfig().square_corners_xy((0.0, 0.0)))
        q = sim.plant.q
        build, publish, build_cdr, publish_cdr = [], [], [], []
        for k in range(max(100, periods // 5)):
            t0 = time.perf_counter()
            msg = markers.to_msg(k * 0.002, q)
            t1 = time.perf_counter()
            pub.publish(msg)
            t2 = time.perf_counter()
            data = markers.to_cdr(k * 0.002, q)
            t3 = time.perf_counter()
            pub.publish(data)
            t4 = time.perf_counter()
            build.append(t1 - t0)
            publish.append(t2 - t1)
            build_cdr.append(t3 - t2)
            publish_cdr.append(t4 - t3)
        node.destroy_node()
        costs = {}
        for label, rate, listener in (("off", 0.0, False), ("on", RATE_HZ, True)):
            namespace = f"/bench_markers_{label}"
            sim_node = _sim_node(ctx, rate, namespace)
            viewer = rclpy.create_node("bench_viewer", context=ctx)
            if listener:  # a subscriber: the markers are delivered, as to a recorder
                viewer.create_subscription(MarkerArray,
                                           topics.in_namespace(namespace, topics.ROBOT_MARKERS),
                                           lambda m: None,
                                           qos.MARKERS_QOS, raw=True)
                deadline = time.monotonic() + 10.0
                while sim_node._pub["markers"].get_subscription_count() == 0 and \
                        time.monotonic() < deadline:
                    time.sleep(0.01)
            costs[label] = _period_costs(sim_node, periods)
            viewer.destroy_node()
            sim_node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    off = None  # what a node with markers off evaluates each period
    check_s = min(timeit.repeat(lambda: off is not None and off.due(0.0), number=10000,
                                repeat=5)) / 10000
    n_on = int(np.ceil(periods * 0.002 * RATE_HZ))
    return {"periods": periods, "step": _ms(step), "to_msg": _ms(build),
            "publish": _ms(publish), "to_cdr": _ms(build_cdr),
            "publish_cdr": _ms(publish_cdr), "period_off": _ms(costs["off"]),
            "period_on": _ms(costs["on"]), "arrays_on": n_on,
            "off_check_ns": check_s * 1e9, "markers": len(msg.markers)}


def print_marker_cost(r: dict) -> None:
    def line(label, m):
        print(f"  {label:<62} {m['mean']:8.3f} {m['p50']:8.3f} {m['p99']:8.3f} {m['n']:>6d}")
    print(f"/robot/markers cost ({r['markers']} markers per MarkerArray, {RATE_HZ:g} Hz of sim "
          f"time, 500 Hz control), ms")
    print(f"  {'':<62} {'mean':>8} {'p50':>8} {'p99':>8} {'calls':>6}")
    line("baseline: Simulation.step (one 2 ms control period)", r["step"])
    line("per MarkerArray: RobotMarkers.to_cdr (FK + poses into bytes)", r["to_cdr"])
    line("per MarkerArray: publish its bytes (no subscriber)", r["publish_cdr"])
    line("baseline: RobotMarkers.to_msg (FK + refill rclpy Markers)", r["to_msg"])
    line("baseline: publish the message (serialize, no subscriber)", r["publish"])
    line("sim_node period (advance), markers.rate_hz 0", r["period_off"])
    line(f"sim_node period (advance), markers.rate_hz {RATE_HZ:g}, a subscriber",
         r["period_on"])
    per_array = r["to_cdr"]["mean"] + r["publish_cdr"]["mean"]
    per_msg = r["to_msg"]["mean"] + r["publish"]["mean"]
    print(f"  one MarkerArray as the nodes publish it (bytes): {per_array:.3f} ms = "
          f"{per_array / r['step']['mean']:.1f} plant periods; at {RATE_HZ:g} Hz "
          f"{per_array * RATE_HZ / 1e3 * 100:.2f} % of one core (as an rclpy message: "
          f"{per_msg:.3f} ms)")
    print(f"  markers off: {r['off_check_ns']:.0f} ns per period (one `is None` test) = "
          f"{r['off_check_ns'] * 1e-6 / r['step']['mean'] * 100:.4f} % of a plant period")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=1500)
    ap.add_argument("--domain-id", type=int, default=bench_domain_id())
    opts = ap.parse_args(argv)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(opts.domain_id)
    print_marker_cost(marker_cost(opts.periods, domain_id=opts.domain_id))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
