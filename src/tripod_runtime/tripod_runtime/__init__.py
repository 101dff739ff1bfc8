"""tripod_runtime: the rclpy node runtime every node shell shares (DESIGN.md section 1).

Modules by concern (import them directly):

- `parameters`: config dataclasses from the node's parameters, defaults declared, live
  changes judged; the Node options of every shell (`node_options`).
- `spinning`: the executor (`make_executor`) and every bounded spin (`spin_while`).
- `counters`: what a node counts for /diagnostics (rejections, publications, MuJoCo).
- `notices`: a core's notices on the node's log (`NoticeLog`).
- `clock`: the sim clock guard (`guard_sim_clock`).
- `graph`: publishers of an input, a second simulator refused, `SourceCheck`;
  `sources`: its pure rules (no rclpy).
- `realtime`: the SCHED_FIFO priority of a node process (no rclpy).
- `process`: `run`, the entry point of every node process (signals, gc.freeze).
- `node_cli`, `version`: the command lines of the tools that start a node (no rclpy).
"""
