"""The robot as 3D markers on /robot/markers for Foxglove's 3D panel (issue 13).

Pure (no rclpy). `robot_markers_to_msg` turns numpy arrays into a visualization_msgs/MarkerArray
in frame ``world`` and, like every ``*_to_msg`` of the contract, refuses NaN/Inf
(`MessageError` "nonfinite"). `RobotMarkers` is what a node holds: a `RateSchedule` on sim
time, a scratch MjData and the `RobotModel` whose geoms (the MJCF's, one source of truth) give
every shape.

Namespaces (``<ns>`` is ``truth`` for the simulator, ``estimate`` for the estimator's
translucent copy); every marker carries the stamp of the state it shows:

- ``<ns>/links``: every geom of the robot (base, links, foot spheres, gripper); a capsule is a
  CYLINDER for its segment plus a SPHERE_LIST for its two end caps.
- ``<ns>/feet``: a small SPHERE at each foot's contact point (`RobotModel.contact_points`).
- ``<ns>/support``: the support triangle of the three contact points (LINE_STRIP, closed).
- ``<ns>/com``: a SPHERE at the whole-body centre of mass (`RobotModel.com`).
- ``<ns>/com_projection``: a flat CYLINDER at its ground projection (x, y, 0).
- ``reference/square``: the 9 cm reference square on the ground (LINE_STRIP, closed).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

from tripod_common.errors import MessageError
from tripod_common.params import finite_nonnegative
from tripod_common.schedule import RateSchedule
from tripod_description import GeomShapes, RobotModel
from tripod_msgs_py.cdr import FixedLayoutWriter
from tripod_msgs_py.conversions import (
    WORLD_FRAME,
    StampLike,
    _out_array,
    _sec_nanosec,
    _stamp,
)

TRUTH_NS = "truth"
ESTIMATE_NS = "estimate"
SQUARE_NS = "reference/square"
ESTIMATE_ALPHA = 0.35          # the estimate's copy is see-through, so the truth shows inside
CONTACT_DIAMETER_M = 0.010     # contact point dots: visible, smaller than the 30 mm foot
COM_DIAMETER_M = 0.02
COM_PROJECTION = (0.03, 0.002)  # disc diameter, thickness (m)
LINE_WIDTH_M = 0.003
CONTACT_RGBA = (0.85, 0.1, 0.1, 1.0)
SUPPORT_RGBA = (0.1, 0.6, 0.2, 1.0)
COM_RGBA = (1.0, 0.55, 0.0, 1.0)
SQUARE_RGBA = (0.1, 0.3, 0.9, 1.0)
_IDENTITY = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class MarkersConfig:
    """The ``markers.*`` parameters of the simulator and the estimator."""

    rate_hz: float = 30.0  # MarkerArrays per second of sim time; 0: off (no publisher, no work)

    def __post_init__(self):
        finite_nonnegative("rate_hz", self.rate_hz)


class _Markers:
    """Hands out the markers of one MarkerArray in order. Those of ``out`` (a MarkerArray built
    by the same call with the same shapes and options) are reused and only their stamp, pose
    and points refilled, so a periodic publisher allocates nothing after its first message
    (building ~30 rclpy Markers costs several times more than refilling them)."""

    def __init__(self, stamp, frame_id: str, out: MarkerArray | None):
        self.stamp, self.frame_id = stamp, frame_id
        self.reuse = list(out.markers) if out is not None else []
        self.markers: list[Marker] = []

    def add(self, ns: str, mid: int, kind: int, rgba, scale, pos, quat_wxyz=_IDENTITY,
            points=None) -> None:
        """pos [3], quat_wxyz [4], points [k x 3]: lists of floats or float arrays."""
        k = len(self.markers)
        m = self.reuse[k] if k < len(self.reuse) else None
        if m is None or m.id != mid or m.type != kind or m.ns != ns:
            m = Marker(ns=ns, id=mid, type=kind, action=Marker.ADD)
            m.header.frame_id = self.frame_id
            m.scale.x, m.scale.y, m.scale.z = (float(v) for v in scale)
            # ColorRGBA is float32: round here, so the message equals what a reader decodes
            m.color.r, m.color.g, m.color.b, m.color.a = np.asarray(rgba, np.float32).tolist()
        m.header.stamp = self.stamp
        p, o = m.pose.position, m.pose.orientation
        p.x, p.y, p.z = _floats(pos)
        o.w, o.x, o.y, o.z = _floats(quat_wxyz)
        if points is not None:
            m.points = [Point(x=x, y=y, z=z) for x, y, z in _floats(points)]
        self.markers.append(m)


def _floats(a) -> list:
    return a.tolist() if isinstance(a, np.ndarray) else list(a)


def _closed(rows: np.ndarray) -> np.ndarray:
    return np.vstack([rows, rows[:1]])


def _add_links(mk: _Markers, shapes: GeomShapes, ns: str, alpha) -> None:
    n = len(shapes.kinds)
    size = _out_array("shapes.size", shapes.size, (n, 3))
    pos = _out_array("shapes.pos", shapes.pos, (n, 3))
    quat = _out_array("shapes.quat_wxyz", shapes.quat_wxyz, (n, 4))
    rgba = _out_array("shapes.rgba", shapes.rgba, (n, 4)).copy()
    if alpha is not None:
        rgba[:, 3] = alpha
    mid = 0
    for kind, s, p, q, c in zip(shapes.kinds, size, pos, quat, rgba):
        r = s[0]
        if kind == "sphere":
            mk.add(ns, mid, Marker.SPHERE, c, (2 * r,) * 3, p, q)
        elif kind == "box":
            mk.add(ns, mid, Marker.CUBE, c, 2 * s, p, q)
        elif kind in ("cylinder", "capsule"):  # both along the geom's z axis, half-length s[1]
            mk.add(ns, mid, Marker.CYLINDER, c, (2 * r, 2 * r, 2 * s[1]), p, q)
            if kind == "capsule":  # the two end caps, in the geom's frame
                mid += 1
                mk.add(ns, mid, Marker.SPHERE_LIST, c, (2 * r,) * 3, p, q,
                       points=((0.0, 0.0, -s[1]), (0.0, 0.0, s[1])))
        else:
            raise MessageError("value", f"shapes.kinds: no marker for a {kind!r}",
                               field="shapes.kinds")
        mid += 1


def robot_markers_to_msg(stamp: StampLike, shapes: GeomShapes, *, ns: str,
                         alpha: float | None = None, contact_points=None, com=None,
                         square_xy=None, frame_id: str = WORLD_FRAME,
                         out: MarkerArray | None = None) -> MarkerArray:
    """/robot/markers: the robot's geoms, and optionally its contact points [3 x 3] with their
    support triangle, its centre of mass [3] with the ground projection, and the reference
    square's corners [4 x 2] (namespaces in the module docstring).

    ``alpha`` in [0, 1] replaces every link's opacity (None: the MJCF colours). ``out``: the
    MarkerArray an earlier call with the same shapes and options returned, refilled and
    returned instead of a new one (publish it before). Raises MessageError ("nonfinite",
    "length") for NaN/Inf or a wrong shape, before anything of ``out`` is changed.
    """
    if alpha is not None and not (math.isfinite(alpha) and 0.0 <= alpha <= 1.0):
        raise MessageError("value", f"alpha must be in [0, 1], got {alpha!r}", field="alpha")
    # every check before the first change of ``out`` (the shapes: in _add_links, first)
    cp = None if contact_points is None else _out_array("contact_points", contact_points, (3, 3))
    c = None if com is None else _out_array("com", com, (3,))
    sq = None if square_xy is None else _out_array("square_xy", square_xy, (4, 2))
    mk = _Markers(_stamp(stamp), frame_id, out)
    _add_links(mk, shapes, f"{ns}/links", alpha)
    a = 1.0 if alpha is None else alpha
    if cp is not None:
        for i, p in enumerate(cp):
            mk.add(f"{ns}/feet", i, Marker.SPHERE, (*CONTACT_RGBA[:3], a),
                   (CONTACT_DIAMETER_M,) * 3, p)
        mk.add(f"{ns}/support", 0, Marker.LINE_STRIP, (*SUPPORT_RGBA[:3], a),
               (LINE_WIDTH_M, 0.0, 0.0), (0.0, 0.0, 0.0), points=_closed(cp))
    if c is not None:
        mk.add(f"{ns}/com", 0, Marker.SPHERE, (*COM_RGBA[:3], a), (COM_DIAMETER_M,) * 3, c)
        d, h = COM_PROJECTION
        mk.add(f"{ns}/com_projection", 0, Marker.CYLINDER, (*COM_RGBA[:3], a), (d, d, h),
               (c[0], c[1], 0.0))
    if sq is not None:
        mk.add(SQUARE_NS, 0, Marker.LINE_STRIP, SQUARE_RGBA, (LINE_WIDTH_M, 0.0, 0.0),
               (0.0, 0.0, 0.0), points=_closed(np.column_stack([sq, np.zeros(4)])))
    if out is None:
        return MarkerArray(markers=mk.markers)
    out.markers = mk.markers
    return out


class RobotMarkers:
    """The markers one node publishes: ``due(t_s)`` on sim time, then ``to_msg(t_s, q)``.

    ``overlays``: also the contact points, support triangle and CoM (the simulator's truth);
    ``square_xy`` [4 x 2]: the reference square's corners, or None.
    """

    def __init__(self, robot: RobotModel, cfg: MarkersConfig, *, ns: str,
                 alpha: float | None = None, overlays: bool = True, square_xy=None):
        self.robot = robot
        self._msg: MarkerArray | None = None
        self.ns, self.alpha, self.overlays = ns, alpha, overlays
        self.square_xy = None if square_xy is None else _out_array("square_xy", square_xy,
                                                                   (4, 2)).copy()
        self.schedule = RateSchedule(cfg.rate_hz)
        self._data = robot.make_data()
        self._qd = np.zeros(robot.mj.nv)  # the shapes depend on positions only
        self._writer: FixedLayoutWriter | None = None  # `to_cdr`'s, from its first message
        kinds = robot.geom_shapes(self._data).kinds  # a capsule is two markers (_add_links)
        self._link_geoms = np.array([g for g, k in enumerate(kinds)
                                     for _ in range(2 if k == "capsule" else 1)])

    def due(self, t_s: float) -> bool:
        return self.schedule.due(t_s)

    def to_msg(self, stamp: StampLike, q) -> MarkerArray:
        """The MarkerArray of the robot at q [18], stamped ``stamp``; the same message object
        every call, refilled (publish it before the next call)."""
        q = _out_array("q", q, (self.robot.mj.nq,))
        self.robot.set_state(self._data, q, self._qd)
        extra = {}
        if self.overlays:
            extra = {"contact_points": self.robot.contact_points(self._data),
                     "com": self.robot.com(self._data)}
        self._msg = robot_markers_to_msg(stamp, self.robot.geom_shapes(self._data), ns=self.ns,
                                         alpha=self.alpha, square_xy=self.square_xy,
                                         out=self._msg, **extra)
        return self._msg

    def to_cdr(self, stamp: StampLike, q) -> bytes:
        """`to_msg` as CDR bytes, for ``Publisher.publish``: the same message, its poses and
        stamps written into the bytes of the first (`cdr.FixedLayoutWriter`) instead of
        refilling ~30 rclpy Markers and serializing them (0.9 ms a MarkerArray, now about a
        seventh of it; issue 24). The same checks: MessageError for NaN/Inf."""
        if self._writer is None:
            msg = self.to_msg(stamp, q)  # the reference message: its layout, its checks
            for m in msg.markers:  # (they share one Time: a stamp of its own each)
                m.header.stamp = Time(sec=m.header.stamp.sec, nanosec=m.header.stamp.nanosec)
            self._writer = FixedLayoutWriter(msg, _variable_doubles(msg), [
                m.header.stamp for m in msg.markers])
        q = _out_array("q", q, (self.robot.mj.nq,))
        robot, data = self.robot, self._data
        robot.set_state(data, q, self._qd)
        shapes = robot.geom_shapes(data)
        poses = [np.hstack([shapes.pos, shapes.quat_wxyz[:, [1, 2, 3, 0]]])[self._link_geoms]]
        points = ()
        if self.overlays:
            cp, c = robot.contact_points(data), robot.com(data)
            poses += [np.hstack([cp, np.tile(_XYZW_IDENTITY, (3, 1))]),  # feet
                      [(0.0, 0.0, 0.0, *_XYZW_IDENTITY)],  # the support triangle's frame
                      [(*c, *_XYZW_IDENTITY)], [(c[0], c[1], 0.0, *_XYZW_IDENTITY)]]
            points = _closed(cp).ravel()
        if self.square_xy is not None:
            poses.append([(0.0, 0.0, 0.0, *_XYZW_IDENTITY)])
        values = np.concatenate([np.vstack(poses).ravel(), points])
        if not np.all(np.isfinite(values)):
            raise MessageError("nonfinite", "markers: refusing to publish NaN/Inf poses",
                               field="markers")
        return self._writer.pack(*_sec_nanosec(stamp), values)


_XYZW_IDENTITY = (0.0, 0.0, 0.0, 1.0)


def _variable_doubles(msg: MarkerArray) -> list[tuple[object, str]]:
    """The fields `RobotMarkers.to_cdr` writes, in its order: each marker's pose (position x y
    z, orientation x y z w), then the support triangle's points."""
    fields = []
    for m in msg.markers:
        p, o = m.pose.position, m.pose.orientation
        fields += [(p, "x"), (p, "y"), (p, "z"), (o, "x"), (o, "y"), (o, "z"), (o, "w")]
    for m in msg.markers:
        if m.ns.endswith("/support"):
            fields += [(pt, a) for pt in m.points for a in ("x", "y", "z")]
    return fields


def truth_markers(robot: RobotModel, cfg: MarkersConfig, *, square_xy) -> RobotMarkers | None:
    """The simulator's markers (robot, feet, support, CoM, square); None when rate_hz is 0."""
    if cfg.rate_hz == 0:
        return None
    return RobotMarkers(robot, cfg, ns=TRUTH_NS, square_xy=square_xy)


def estimate_markers(robot: RobotModel, cfg: MarkersConfig) -> RobotMarkers | None:
    """The estimator's translucent copy of the robot alone; None when rate_hz is 0."""
    if cfg.rate_hz == 0:
        return None
    return RobotMarkers(robot, cfg, ns=ESTIMATE_NS, alpha=ESTIMATE_ALPHA, overlays=False)
