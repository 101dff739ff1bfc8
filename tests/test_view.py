"""tripod-view (issue 13): a real WebSocket client subscribes over Foxglove's protocol and
decodes what a real sim_node publishes, with the schema the server advertised. Both run in a
namespace (issue 18): the viewer serves the run of its own under the contract's names."""
import json
import os
import select
import struct
import subprocess
import sys
import threading
import time

import numpy as np
from mcap_ros2._dynamic import generate_dynamic
from rclpy.executors import SingleThreadedExecutor
from websockets.sync.client import connect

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
