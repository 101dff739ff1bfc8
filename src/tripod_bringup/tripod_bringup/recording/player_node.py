"""player_node / tripod-play: republishes a recording in recorded time (issue 6).

Publishes the CDR bytes as recorded (no re-serialization) on the recorded topics (or their
remapped names), each with the contract's QoS, at the recorded log-time offsets divided by
``rate``; the recorded /clock too unless ``clock`` is false. Ends (shuts its context down,
exit code 0) after the last message. It publishes under its own namespace (``--ros-args -r
__ns:=/run2``), whatever namespace the recorded run had (issue 18).
"""
from __future__ import annotations

import sys
import time
from functools import partial
from typing import Callable

from rclpy.node import Node

from tripod_bringup.recording.mcap_file import RecordingError, open_recording
from tripod_bringup.recording.player import PlayerConfig, due, parse_remaps, playback
from tripod_common.params import ParameterError
from tripod_msgs_py import qos, topics
from tripod_runtime.parameters import declare_config, node_options
from tripod_runtime.process import run

TICK_S = 0.001  # timer period of the pacing loop
END_LINGER_S = 0.5  # after the last message, let reliable readers take it before shutting down


class PlayerNode(Node):
    """``now``: the steady clock of the pacing (a test injects one; default time.monotonic)."""

    def __init__(self, *, now: Callable[[], float] = time.monotonic, **kwargs):
        super().__init__("player_node", **node_options(**kwargs))
        self._now = now
        self.cfg: PlayerConfig = declare_config(self, {"": PlayerConfig})[""]
        if not self.cfg.file:
            raise ParameterError("player_node: parameter 'file' must name an MCAP recording")
        try:
            rec = open_recording(self.cfg.file)
            self.outgoing = playback(rec, topics=self.cfg.topics, clock=self.cfg.clock,
                                     remap=parse_remaps(self.cfg.remap))
        except (RecordingError, ValueError) as exc:
            raise ParameterError(f"player_node: {exc}") from exc
        self._pubs = {}
        contract = rec.contract_topics()
        for out in self.outgoing:
            src = contract.get(out.message.topic, out.message.topic)
            if out.topic not in self._pubs:
                if src not in topics.TOPIC_TYPES:
                    raise ParameterError(f"player_node: recorded topic {src!r} is not in the "
                                         f"contract; select others with 'topics'")
                self._pubs[out.topic] = self.create_publisher(
                    topics.topic_type(src), topics.node_topic(out.topic),
                    qos.offered(qos.TOPIC_QOS[src]))
        self.sent = 0
        self.exit_code = 0
        self._start = None
        self._finished_s = None
        self._t_created = self._now()
        self._timer = self.create_timer(TICK_S, self._tick)
        self.get_logger().info(f"playing {len(self.outgoing)} messages of {self.cfg.file} at "
                               f"rate {self.cfg.rate:g} on {sorted(self._pubs)}")

    def _tick(self) -> None:
        now = self._now()
        if self._start is None:
            if now - self._t_created < self.cfg.start_delay_s:
                return
            self._start = now
        if self._finished_s is not None:
            if now - self._finished_s >= END_LINGER_S:
                self._timer.cancel()
                self.context.try_shutdown()  # the end of the recording ends the node
            return
        end = due(self.outgoing, self.sent, now - self._start, self.cfg.rate)
        for out in self.outgoing[self.sent:end]:
            self._pubs[out.topic].publish(out.message.data)
        self.sent = end
        if self.sent >= len(self.outgoing):
            self._finished_s = now
            self.get_logger().info(f"played {self.sent} messages in {now - self._start:.2f} s")


def main(args=None):
    raise SystemExit(run(PlayerNode, args))


def cli_main(argv=None):
    """``tripod-play FILE.mcap [options] [--ros-args ...]`` (node_cli.play_argv)."""
    from tripod_runtime.node_cli import play_argv
    args = play_argv(sys.argv[1:] if argv is None else argv, description=__doc__.split("\n")[0])
    raise SystemExit(run(partial(PlayerNode), args))


if __name__ == "__main__":
    main()
