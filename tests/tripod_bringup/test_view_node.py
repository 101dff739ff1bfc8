"""tripod-view (issue 13): a real WebSocket client subscribes over Foxglove's protocol and
decodes what a real sim_node publishes, with the schema the server advertised. Both run in a
namespace (issue 18): the viewer serves the run of its own under the contract's names.

tripod-view's parameters (issue 29): Foxglove's Parameters capability over the run's nodes'
own parameter services, driven by a real WebSocket client speaking Foxglove's protocol.

A lock-step run of the three nodes in this process, in a namespace, paused after its start
(sim_node ~/pause) so that the test sees a change wait for the next period; tripod-view in a
process of its own in the same namespace. The client lists every node's parameters, sets a
DHSMC gain (the node's value is the new one at once, the law's from the first period after the
pause), sends a float array as JSON integers (taken as floats), follows a change made on the
ROS side (subscribed), and sends a negative gain and a new law, refused: the values stay, and
the node's reason comes back as an error status.
"""
from __future__ import annotations

import json
import os
import select
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from mcap_ros2._dynamic import generate_dynamic
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool
from websockets.sync.client import connect

from tests.faults_support import Pipeline, node_args
from tripod_bringup.view.foxglove_relay import like, parameter_name, split_parameter_name
from tripod_msgs_py import topics
from tripod_sim.sim_node import SimNode

SUBPROTOCOL = "foxglove.sdk.v1"   # what the foxglove-sdk server speaks (it refuses others)
MESSAGE_DATA = 0x01               # binary opcode: subscription id u32, log time u64, payload
WALL_DEADLINE_S = 60.0            # against a hang only (discovery takes 0.1 to 3 s here)
WANTED = (topics.JOINT_STATES, topics.ROBOT_MARKERS)
NAMESPACE = "/viewed"


def _read_url(proc, deadline: float) -> str:
    """The ws:// address tripod-view prints on its first line."""
    buf = b""
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            chunk = os.read(proc.stdout.fileno(), 4096)
            if not chunk:
                break
            buf += chunk
            for line in buf.decode(errors="replace").splitlines():
                if line.startswith("tripod-view: serving") and " on ws://" in line:
                    return line.rsplit(" on ", 1)[1].strip()
        if proc.poll() is not None:
            break
    raise AssertionError(f"tripod-view printed no address: {buf.decode(errors='replace')!r}")


def test_view_serves_joint_states_and_markers(ros_context):
    # lock-step, no controller: re-sends t = 0 every 0.1 s
    sim = SimNode(context=ros_context, cli_args=["--ros-args", "-r", f"__ns:={NAMESPACE}"])
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(sim)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05)
                                               for _ in iter(stop.is_set, True)], daemon=True)
    spinner.start()
    proc = subprocess.Popen(
        [sys.executable, "-c", "from tripod_bringup.view.view_node import cli_main; cli_main()",
         "--host", "127.0.0.1", "--port", "0", "--topics", *WANTED, topics.CLOCK,
         "--ros-args", "-r", f"__ns:={NAMESPACE}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + WALL_DEADLINE_S
    decoded = {}
    try:
        url = _read_url(proc, deadline)
        assert url.startswith("ws://127.0.0.1:")
        with connect(url, subprotocols=[SUBPROTOCOL], open_timeout=10) as ws:
            channels = {}
            while not all(t in channels for t in WANTED):
                m = json.loads(ws.recv(timeout=max(0.1, deadline - time.monotonic())))
                if m["op"] == "serverInfo":
                    assert "time" in m["capabilities"]
                if m["op"] == "advertise":
                    channels.update({c["topic"]: c for c in m["channels"]})
            subs = {i + 1: channels[t] for i, t in enumerate(WANTED)}
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": c["id"]} for i, c in subs.items()]}))
            while len(decoded) < len(WANTED):
                frame = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
                if isinstance(frame, str) or frame[0] != MESSAGE_DATA:
                    continue
                sub_id, log_ns = struct.unpack_from("<IQ", frame, 1)
                c = subs[sub_id]
                assert (c["encoding"], c["schemaEncoding"]) == ("cdr", "ros2msg")
                decode = generate_dynamic(c["schemaName"], c["schema"])[c["schemaName"]]
                decoded[c["topic"]] = (log_ns, decode(frame[13:]))
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=20)
        stop.set()
        spinner.join(timeout=10)
        ex.remove_node(sim)
        sim.destroy_node()
        ex.shutdown()
    # what the simulator published at t = 0, decoded by the client from the advertised schema
    _, joints = decoded[topics.JOINT_STATES]
    assert list(joints.name) == list(sim.sim.robot.actuated_names)
    np.testing.assert_allclose(joints.position, sim.sim.robot.stance_q()[6:], atol=0.01)
    log_ns, markers = decoded[topics.ROBOT_MARKERS]
    assert log_ns == 0  # the log time is the stamp: sim time 0
    feet = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z]
                     for m in markers.markers if m.ns == "truth/feet"])
    data = sim.sim.robot.make_data()
    sim.sim.robot.set_state(data, sim.sim.robot.stance_q(), np.zeros(18))
    np.testing.assert_allclose(feet, sim.sim.robot.contact_points(data), rtol=0, atol=1e-12)
    assert proc.returncode == 0, err.decode(errors="replace")[-2000:]


TUNED_NAMESPACE = "/tuned"
PARAMETERS_WALL_DEADLINE_S = 90.0  # against a hang only
STATUS_ERROR = 2        # level of an error status in Foxglove's protocol


@pytest.mark.core
def test_app_names_and_values():
    assert parameter_name("controller_node", "k1") == "/controller_node.k1"
    assert split_parameter_name("/controller_node.scenario.laps") == \
        ("controller_node", "scenario.laps")  # the node's name has no dot; the rest is its
    for bad in ("controller_node.k1", "/controller_node", "/.k1", "/controller_node."):
        with pytest.raises(ValueError, match="expected /<node>.<parameter>"):
            split_parameter_name(bad)
    # JSON's numbers in the parameter's own type where nothing is lost, else as sent
    assert like(25.0, 30) == 30.0 and isinstance(like(25.0, 30), float)
    assert like([1.0, 2.0], [3, 4]) == [3.0, 4.0]
    assert like(1, 3) == 3 and like(1, 2.5) == 2.5  # an integer parameter: the node judges
    assert like(25.0, True) is True and like([1.0], ["a"]) == ["a"]
    assert like("dhsmc", "id") == "id"


def _wait(predicate, deadline: float) -> bool:
    """Poll ``predicate`` (the nodes spin in their own thread) until true or the deadline."""
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


class Session:
    """The client's side: requests by id, answers and statuses as they come."""

    def __init__(self, ws, deadline: float):
        self.ws, self.deadline = ws, deadline
        self.statuses: list[dict] = []
        self.updates: list[dict] = []  # parameterValues of no request: subscribed updates
        self.server_info: dict = {}

    def _next(self) -> dict | None:
        frame = self.ws.recv(timeout=max(0.1, self.deadline - time.monotonic()))
        if not isinstance(frame, str):
            return None  # a message on a channel: not ours here
        m = json.loads(frame)
        if m["op"] == "serverInfo":
            self.server_info = m
        elif m["op"] == "status":
            self.statuses.append(m)
        elif m["op"] == "parameterValues" and not m.get("id"):
            self.updates.extend(m["parameters"])
        return m

    def request(self, op: str, rid: str, **fields) -> dict:
        """Send ``op`` with id ``rid``; its parameterValues answer as {name: value}."""
        self.ws.send(json.dumps({"op": op, "id": rid, **fields}))
        while True:
            m = self._next()
            if m and m["op"] == "parameterValues" and m.get("id") == rid:
                return {p["name"]: p.get("value") for p in m["parameters"]}

    def update(self, name: str, value) -> None:
        """Wait for a subscribed update of ``name`` to ``value``."""
        while not any(p["name"] == name and p.get("value") == value for p in self.updates):
            self._next()

    def status_containing(self, text: str) -> dict:
        while not any(text in s["message"] for s in self.statuses):
            self._next()
        return next(s for s in self.statuses if text in s["message"])


def test_foxglove_lists_sets_and_sees_a_refusal_of_the_run_s_parameters(ros_context):
    pipe = Pipeline(ros_context, node_args("--duration", "30", "--namespace", TUNED_NAMESPACE))
    sim, ctrl = pipe.nodes["sim_node"], pipe.nodes["controller_node"]
    pause = sim.create_client(SetBool, "~/pause")
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [pipe.executor.spin_once(timeout_sec=0.05)
                                               for _ in iter(stop.is_set, True)], daemon=True)
    spinner.start()
    proc = None
    deadline = time.monotonic() + PARAMETERS_WALL_DEADLINE_S
    try:
        assert _wait(lambda: sim.sim.t_s >= 0.02, deadline), "the run did not start"
        assert _wait(pause.service_is_ready, deadline)
        paused = pause.call_async(SetBool.Request(data=True))
        assert _wait(paused.done, deadline) and paused.result().success
        t_paused = sim.sim.t_s
        proc = subprocess.Popen(
            [sys.executable, "-c", "from tripod_bringup.view.view_node import cli_main; cli_main()",
             "--host", "127.0.0.1", "--port", "0", "--topics", topics.CLOCK,
             "--ros-args", "-r", f"__ns:={TUNED_NAMESPACE}"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        url = _read_url(proc, deadline)
        with connect(url, subprotocols=[SUBPROTOCOL], open_timeout=10) as ws:
            s = Session(ws, deadline)
            while not s.server_info:
                s._next()
            assert {"parameters", "parametersSubscribe"} <= set(s.server_info["capabilities"])
            # every node's parameters, once the viewer has discovered their services
            want = ("/sim_node.seed", "/estimator_node.q_base_position_m",
                    "/controller_node.k1")
            listing, attempt = {}, 0
            while not all(n in listing for n in want) and time.monotonic() < deadline:
                attempt += 1
                listing = s.request("getParameters", f"all{attempt}", parameterNames=[])
                time.sleep(0.05 if not listing else 0.0)  # (discovery: polled, bounded)
            assert all(n in listing for n in want), sorted(listing)
            k1 = list(ctrl.get_parameter("k1").value)
            assert listing["/controller_node.k1"] == k1
            assert listing["/controller_node.controller"] == "dhsmc"
            assert listing["/sim_node.lock_step"] is True
            # all of them, as the node lists them itself
            assert {n.partition(".")[2] for n in listing if n.startswith("/controller_node.")} \
                == set(ctrl.list_parameters([], 0).names)

            # a DHSMC gain, set during the (paused) run: the node's value at once, the law's
            # from the next period
            k1_new = [1.5 * v for v in k1]
            answer = s.request("setParameters", "set", parameters=[
                {"name": "/controller_node.k1", "value": k1_new}])
            assert answer == {"/controller_node.k1": k1_new}
            assert list(ctrl.get_parameter("k1").value) == k1_new
            assert list(ctrl.ctrl.law.cfg.k1) == k1  # no period since the change
            # integers where floats are due (JSON has no float type): taken as floats
            answer = s.request("setParameters", "ints", parameters=[
                {"name": "/controller_node.k2", "value": [150] * 18}])
            assert answer == {"/controller_node.k2": [150.0] * 18}
            # a change made on the ROS side reaches a client subscribed to the parameter
            ws.send(json.dumps({"op": "subscribeParameterUpdates",
                                "parameterNames": ["/controller_node.k2"]}))
            s.request("getParameters", "sync", parameterNames=[])  # (the subscription is in)
            [result] = ctrl.set_parameters([Parameter("k2", value=[160.0] * 18)])
            assert result.successful, result.reason
            s.update("/controller_node.k2", [160.0] * 18)
            resumed = pause.call_async(SetBool.Request(data=False))
            assert _wait(resumed.done, deadline)
            assert _wait(lambda: sim.sim.t_s >= t_paused + 0.004, deadline)  # 2 periods
            assert list(ctrl.ctrl.law.cfg.k1) == k1_new
            assert list(ctrl.ctrl.law.cfg.k2) == [160.0] * 18

            # a negative gain: refused by the node, the value stays, its reason reported
            bad = [-1.0] + k1_new[1:]
            answer = s.request("setParameters", "bad", parameters=[
                {"name": "/controller_node.k1", "value": bad}])
            assert answer == {"/controller_node.k1": k1_new}
            status = s.status_containing("/controller_node.k1")
            assert status["level"] == STATUS_ERROR
            assert status["message"] == ("/controller_node.k1: controller_node: k1: every "
                                         "value must be > 0, got -1.0 at index 0")
            # a parameter fixed at run time: refused with the node's reason
            s.request("setParameters", "law", parameters=[
                {"name": "/controller_node.controller", "value": "id"}])
            status = s.status_containing("/controller_node.controller")
            assert "controller cannot change at run time" in status["message"]
            assert list(ctrl.ctrl.law.cfg.k1) == k1_new
            assert ctrl.get_parameter("controller").value == "dhsmc"
    finally:
        if proc is not None:
            proc.terminate()
            _, err = proc.communicate(timeout=20)
        stop.set()
        spinner.join(timeout=10)
        pipe.close()
    assert proc.returncode == 0, err.decode(errors="replace")[-2000:]
