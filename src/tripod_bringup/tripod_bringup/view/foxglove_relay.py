"""The stack's topics, live in the Foxglove app over Foxglove's WebSocket protocol (issue 13).

Pure (no rclpy): `FoxgloveRelay` is a WebSocket server of Foxglove's own SDK (``foxglove-sdk``)
with one channel per topic, schema ``ros2msg`` (the same complete definitions the recorder
writes into MCAP files) and message encoding ``cdr``. It forwards the CDR bytes exactly as they
came off DDS, so nothing is decoded or re-encoded and the app decodes them as it decodes a
recording. Log times are the messages' stamps (sim time), so the app's timeline is sim time;
the server also advertises the ``Time`` capability and sends /clock as its time.

With a `ParameterBackend` (view_node's: the run's nodes over their own parameter services) it
also offers Foxglove's ``Parameters`` capability (issue 29): the app's Parameters panel lists,
gets and sets every parameter of the run's nodes, named ``/<node>.<parameter>`` (the run's
namespace left out, as its topics are), and follows a change made anywhere (``ros2 param
set`` too: view_node reads /parameter_events). A set is answered with each parameter's value as the
node then has it; a change the node refused keeps its old value, and the node's reason goes
to the client as an error status, ``/<node>.<parameter>: <reason>``. The backend's calls
block the SDK's thread that asked (bounded by the backend's timeout), never the relay's
publishing, which runs on the node's executor.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import foxglove
from foxglove import Parameter, ParameterType
from foxglove.websocket import Capability, ServerListener, StatusLevel

from tripod_msgs_py import topics
from tripod_msgs_py.cdr import SEQUENCE_STAMPED_TYPES, cdr_leading_stamp_ns
from tripod_msgs_py.mcap_schema import ros2msg_schema

SERVER_NAME = "tripod"


@dataclass(frozen=True)
class ViewConfig:
    """Parameters of view_node (``tripod-view``)."""

    host: str = "127.0.0.1"             # interface to listen on (0.0.0.0: every interface)
    port: int = 8765                    # Foxglove's default; 0: any free port
    topics: tuple[str, ...] = topics.ALL_TOPICS  # contract topics to serve
    # nodes of the run (in the viewer's namespace) whose parameters the app sees and sets
    parameter_nodes: tuple[str, ...] = ("sim_node", "estimator_node", "controller_node")
    parameter_timeout_s: float = 2.0    # wall time a node has to answer a parameter request

    def __post_init__(self):
        if not isinstance(self.host, str) or not self.host:
            raise ValueError(f"host must be an address to listen on, got {self.host!r}")
        if isinstance(self.port, bool) or not isinstance(self.port, int) or \
                not 0 <= self.port <= 65535:
            raise ValueError(f"port must be an integer in 0..65535 (0: any free port), got "
                             f"{self.port!r}")
        unknown = [t for t in self.topics if t not in topics.ALL_TOPICS]
        if not self.topics or unknown:
            raise ValueError(f"topics must be a non-empty list of contract topics "
                             f"{list(topics.ALL_TOPICS)}, got unknown "
                             f"{unknown or 'none (empty list)'}")
        bad = [n for n in self.parameter_nodes if not n or "/" in n or "." in n]
        if bad:
            raise ValueError(f"parameter_nodes must be node names (no '/' or '.'), got {bad}")
        if not (math.isfinite(self.parameter_timeout_s) and self.parameter_timeout_s > 0):
            raise ValueError(f"parameter_timeout_s must be a finite time > 0, got "
                             f"{self.parameter_timeout_s!r}")


def parameter_name(node: str, name: str) -> str:
    """The app's name of parameter ``name`` of node ``node``: ``/controller_node.k1``."""
    return f"/{node}.{name}"


def split_parameter_name(full: str) -> tuple[str, str]:
    """(node, parameter) of an app's name; ValueError for a name not of that form."""
    node, dot, name = full.lstrip("/").partition(".")
    if not full.startswith("/") or not dot or not node or not name:
        raise ValueError(f"{full!r} is no parameter of a node of the run (expected "
                         f"/<node>.<parameter>, such as /controller_node.k1)")
    return node, name


def like(current, value):
    """``value`` (as the app sent it: JSON has no float type, 2.0 may come as 2) in the type
    of the parameter's ``current`` value where that loses nothing: an integer for a float,
    integers for a float array. Anything else as it is (the node judges it)."""
    def number(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool)
    if isinstance(current, float) and number(value):
        return float(value)
    if isinstance(current, list) and current and all(isinstance(v, float) for v in current) \
            and isinstance(value, list) and all(number(v) for v in value):
        return [float(v) for v in value]
    return value


def _app_parameter(name: str, value) -> Parameter:
    """A Foxglove parameter; floats and float arrays typed as such (else 2.0 reads as 2)."""
    if isinstance(value, float):
        return Parameter(name, value=value, type=ParameterType.Float64)
    if isinstance(value, list) and value and all(isinstance(v, float) for v in value):
        return Parameter(name, value=value, type=ParameterType.Float64Array)
    return Parameter(name, value=value)


class ParameterBackend(Protocol):
    """The run's nodes' parameters, by app name (`parameter_name`), as plain Python values."""

    def get(self, names: list[str] | None) -> dict:
        """{name: value} of ``names`` (None: every parameter of every node that answers)."""

    def set(self, values: dict) -> dict:
        """{name: "" if the node took the value, else its reason} for each of ``values``."""


class _ParameterListener(ServerListener):
    """Foxglove's parameter requests, answered by a `ParameterBackend`."""

    def __init__(self, backend: ParameterBackend):
        self.backend = backend
        self.server = None  # the server, once started (for the refusals' status)

    def on_get_parameters(self, client, param_names, request_id=None):
        values = self.backend.get(list(param_names) or None)
        return [_app_parameter(n, v) for n, v in values.items()]

    def on_set_parameters(self, client, parameters, request_id=None):
        reasons = self.backend.set({p.name: p.get_value() for p in parameters})
        for name, reason in reasons.items():
            if reason and self.server is not None:
                self.server.publish_status(f"{name}: {reason}", StatusLevel.Error)
        values = self.backend.get(list(reasons))  # as the nodes have them now
        return [_app_parameter(n, v) for n, v in values.items()]


class FoxgloveRelay:
    """A running Foxglove WebSocket server with a channel per topic of ``cfg.topics``."""

    def __init__(self, cfg: ViewConfig, parameters: ParameterBackend | None = None):
        self.cfg = cfg
        self._context = foxglove.Context()  # our own: nothing of the SDK's global state
        self._channels = {}
        self._in_sequence = {}
        for topic in cfg.topics:
            schema = ros2msg_schema(topics.topic_type(topic))
            self._channels[topic] = foxglove.Channel(
                topic, schema=foxglove.Schema(name=schema.name, encoding=schema.encoding,
                                              data=schema.data),
                message_encoding="cdr", context=self._context)
            self._in_sequence[topic] = schema.name in SEQUENCE_STAMPED_TYPES
        listener = _ParameterListener(parameters) if parameters is not None else None
        self.server = foxglove.start_server(
            name=SERVER_NAME, host=cfg.host, port=cfg.port,
            capabilities=[Capability.Time] + ([Capability.Parameters] if listener else []),
            server_listener=listener, supported_encodings=["cdr"], context=self._context)
        if listener is not None:
            listener.server = self.server
        self._last_time_ns = -1

    @property
    def port(self) -> int:
        return self.server.port

    @property
    def url(self) -> str:
        return f"ws://{self.cfg.host}:{self.port}"

    def forward(self, topic: str, data: bytes, *, received_ns: int) -> None:
        """One CDR message of ``topic``: to every client subscribed to it (no work if none)."""
        channel = self._channels[topic]
        if not channel.has_sinks():
            return
        try:
            log_ns = cdr_leading_stamp_ns(data, in_sequence=self._in_sequence[topic])
        except ValueError:  # no readable stamp: the receive time, as the recorder does
            log_ns = received_ns
        channel.log(bytes(data), log_time=log_ns)
        if topic == topics.CLOCK and log_ns != self._last_time_ns:
            self._last_time_ns = log_ns
            self.server.broadcast_time(log_ns)

    def parameters_changed(self, values: dict) -> None:
        """{app name: value} changed on a node (its /parameter_events): to every client
        subscribed to one of them (the app's panel follows a change made anywhere)."""
        self.server.publish_parameter_values([_app_parameter(n, v) for n, v in values.items()])

    def close(self) -> None:
        self.server.stop()


def app_hint(url: str) -> str:
    """What a user does with the URL (printed by tripod-view)."""
    return (f"in the Foxglove app: Open connection -> Foxglove WebSocket -> {url}; "
            f"then Layouts -> Import from file -> docs/foxglove/tripod_layout.json")

