"""The nodes of one run built in this process, from the same ROS arguments the launcher
gives separate processes (tests and ``tripod-launch --in-process`` use it)."""
from __future__ import annotations

from tripod_controller.controller_node import ControllerNode
from tripod_estimator.estimator_node import EstimatorNode
from tripod_sim.sim_node import SimNode

NODE_CLASSES = {"sim_node": SimNode, "estimator_node": EstimatorNode,
                "controller_node": ControllerNode}


def build_nodes(ros_args: dict[str, list[str]], *, context=None) -> dict:
    """{node name: Node} for every node named in ``ros_args`` (``--ros-args ...`` lists)."""
    classes = dict(NODE_CLASSES)
    if "recorder_node" in ros_args:
        from tripod_bringup.recording.recorder_node import RecorderNode
        classes["recorder_node"] = RecorderNode
    nodes = {}
    try:
        for name, args in ros_args.items():
            nodes[name] = classes[name](cli_args=args, context=context)
    except Exception:
        for n in nodes.values():
            n.destroy_node()
        raise
    return nodes
