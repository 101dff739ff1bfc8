"""Pictures of the robot itself from a recording (issue 13): snapshots and an animated GIF.

Pure, headless: matplotlib's Agg backend and Pillow, no OpenGL. Every shape is a geom of the
MJCF placed by `RobotModel.geom_shapes` at the recorded true state (/ground_truth/state), the
same geometry the 3D markers show. Cylinders and boxes are drawn as polygons, capsules as thick
lines, spheres as dots; on the ground the reference square (blue), the support triangle of the
contact points (green) and the CoM's ground projection (orange). A run on the scenario's terrain
(issue 28, from its recording's run info) is drawn in the plant's world: the pads under the
feet, the tilted floor, the payload in the gripper while it is held.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402
from PIL import Image  # noqa: E402

import tripod_bringup.analysis.run_data as an
from tripod_description import RobotModel  # noqa: E402
from tripod_msgs_py import topics  # noqa: E402
from tripod_scenario.scenario import ScenarioConfig  # noqa: E402
from tripod_scenario.terrain import PAYLOAD_BODY, plant_robot  # noqa: E402

PT_PER_M = 330.0          # line widths and dot sizes: points per metre at the figures' scale
CYLINDER_SIDES = 12
VIEW = {"elev": 35.0, "azim": -60.0}  # high enough that the foot behind the base shows
HALF_WIDTH_M = 0.33       # the view spans the feet circle (r 0.30 m) around the base
HEIGHT_M = 0.5
SQUARE_COLOR, SUPPORT_COLOR, COM_COLOR = "tab:blue", "tab:green", "tab:orange"
OVERLAY_ZORDER = 1000
SNAPSHOT_DPI = 90
GIF_FPS = 4               # frames per second of sim time (and of playback: real speed)
GIF_DPI = 80
GRAY_LEVELS = 24          # the GIF's fixed palette: these grays plus the figure's colours


def _rotation(quat_wxyz) -> np.ndarray:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat_wxyz, dtype=np.float64))
    return R.reshape(3, 3)


def _cylinder_faces(p, R, r, half) -> list[np.ndarray]:
    a = np.linspace(0.0, 2 * np.pi, CYLINDER_SIDES, endpoint=False)
    ring = np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros_like(a)])
    bottom = p + (ring - [0, 0, half]) @ R.T
    top = p + (ring + [0, 0, half]) @ R.T
    sides = [np.array([bottom[i], bottom[i - 1], top[i - 1], top[i]])
             for i in range(CYLINDER_SIDES)]
    return [bottom, top, *sides]


def _box_faces(p, R, half) -> list[np.ndarray]:
    c = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
    w = p + c @ R.T
    idx = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))
    return [w[list(f)] for f in idx]


def draw_robot(ax, robot: RobotModel, data, *, alpha: float = 1.0, hidden=()) -> None:
    """Every geom of the robot at the state in ``data`` (after `RobotModel.set_state`) but
    those named in ``hidden``."""
    shapes = robot.geom_shapes(data)
    # painter's order, farthest geom first (the axes draw in zorder, so that the ground
    # overlays can be drawn over the robot)
    el, az = np.radians(ax.elev), np.radians(ax.azim)
    toward_viewer = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    rank = np.argsort(np.argsort(shapes.pos @ toward_viewer))
    for name, kind, s, p, q, rgba, z in zip(shapes.names, shapes.kinds, shapes.size, shapes.pos,
                                            shapes.quat_wxyz, shapes.rgba, rank):
        if name in hidden:
            continue
        color = (*rgba[:3], alpha * rgba[3])
        R = _rotation(q)
        if kind in ("cylinder", "box"):
            faces = _cylinder_faces(p, R, s[0], s[1]) if kind == "cylinder" else \
                _box_faces(p, R, s)
            ax.add_collection3d(Poly3DCollection(faces, facecolor=color, edgecolor=(0, 0, 0, 0.25),
                                                 linewidth=0.3, zorder=z))
        elif kind == "capsule":
            ends = p + np.outer([-s[1], s[1]], R[:, 2])
            ax.plot(ends[:, 0], ends[:, 1], ends[:, 2], color=color, solid_capstyle="round",
                    linewidth=2 * s[0] * PT_PER_M, zorder=z)
        else:  # sphere
            ax.scatter(*p, color=color, s=(2 * s[0] * PT_PER_M) ** 2, depthshade=False, zorder=z)


def draw_terrain(ax, robot: RobotModel) -> None:
    """The plant's ground (`tripod_scenario.terrain.plant_mjcf`): its pads under the feet as
    boxes, and a tilted floor as the outline of the square the view spans."""
    m = robot.mj
    for g in range(m.ngeom):
        if m.geom_bodyid[g] != 0:
            continue
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.geom_quat[g])
        R = R.reshape(3, 3)
        name = m.geom(g).name
        if name.startswith("ground_"):
            faces = _box_faces(m.geom_pos[g], R, m.geom_size[g])
            ax.add_collection3d(Poly3DCollection(
                faces, facecolor=(*m.geom_rgba[g][:3], 0.55), edgecolor=(0, 0, 0, 0.4),
                linewidth=0.3, zorder=0))
        elif name == "floor" and R[2, 2] < 1.0:
            a = HALF_WIDTH_M
            corners = np.array([[-a, -a], [a, -a], [a, a], [-a, a], [-a, -a]])
            n, p0 = R[:, 2], m.geom_pos[g]
            z = (n @ p0 - n[0] * corners[:, 0] - n[1] * corners[:, 1]) / n[2]
            ax.plot(corners[:, 0], corners[:, 1], z, color="0.45",
                    linewidth=0.8, zorder=0)


def _plant(run: an.RunData, robot: RobotModel) -> tuple[RobotModel, "ScenarioConfig | None"]:
    """The robot to draw a run with: the plant's own on the run's terrain (its pads, the
    payload body), else ``robot``."""
    sc = an.terrain_of(run.scenario)
    if sc is None:
        return robot, None
    return plant_robot(sc), sc


def _zmin(sc) -> float:
    """The view's floor: z = 0, or under the lowest ground of an uneven terrain."""
    return 0.0 if sc is None else min(0.0, min(sc.terrain_heights_m) - 0.01)


def _hidden(sc, t_s: float) -> tuple[str, ...]:
    """The payload is drawn only while the gripper holds it."""
    if sc is None or sc.payload_mass_kg == 0:
        return ()
    held = t_s >= sc.payload_attach_s - 1e-9 and \
        (sc.payload_release_s == 0 or t_s < sc.payload_release_s - 1e-9)
    return () if held else (PAYLOAD_BODY,)


def _closed(a: np.ndarray) -> np.ndarray:
    return np.vstack([a, a[:1]])


def draw_ground(ax, square_xy, contact_points, com) -> None:
    """The reference square, the support triangle and the CoM's ground projection (z = 0),
    drawn over the robot (an x-ray view: the CoM falls under the base)."""
    top = dict(zorder=OVERLAY_ZORDER)
    sq = _closed(np.asarray(square_xy))
    ax.plot(sq[:, 0], sq[:, 1], 0.0, color=SQUARE_COLOR, linewidth=1.2, **top)
    tri = _closed(np.asarray(contact_points))
    ax.plot(tri[:, 0], tri[:, 1], 0.0, color=SUPPORT_COLOR, linewidth=1.2, **top)
    ax.scatter(com[0], com[1], 0.0, color=COM_COLOR, s=25, depthshade=False, **top)


def _axes3d(fig, spec, title: str, zmin: float = 0.0):
    ax = fig.add_subplot(spec, projection="3d")
    ax.computed_zorder = False  # draw_robot orders the geoms; the overlays go on top
    ax.view_init(**VIEW)
    ax.set(xlim=(-HALF_WIDTH_M, HALF_WIDTH_M), ylim=(-HALF_WIDTH_M, HALF_WIDTH_M),
           zlim=(zmin, HEIGHT_M))
    ax.set_box_aspect((2 * HALF_WIDTH_M, 2 * HALF_WIDTH_M, HEIGHT_M - zmin))
    ax.set_title(title, fontsize=8)
    ax.tick_params(labelsize=5, pad=0)
    return ax


def _square(run: an.RunData, center_xy) -> np.ndarray:
    return ScenarioConfig(square_side_m=run.scenario["square_side_m"]).square_corners_xy(
        center_xy)


def snapshot_indices(run: an.RunData) -> list[tuple[str, int]]:
    """(label, truth sample index) of the start, each corner of the square (where the
    reference comes closest to it) and the end."""
    tr = an.tracking(run)
    q_d = tr["q_d"]
    corners = _square(run, q_d[0, 0:2])
    out = [("start", 0)]
    for k, c in enumerate(corners, 1):
        i = int(np.argmin(np.linalg.norm(q_d[:, 0:2] - c, axis=1)))
        out.append((f"corner {k}", i))
    out.append(("end", len(q_d) - 1))
    return out


def robot_snapshots(run: an.RunData, robot: RobotModel, out: Path) -> Path:
    """``robot_<run>.png``: the robot at the start, at the four corners and at the end."""
    tr = an.tracking(run)
    square = _square(run, tr["q_d"][0, 0:2])
    robot, terrain = _plant(run, robot)
    data = robot.make_data()
    fig = plt.figure(figsize=(10.5, 6.6))
    for k, (label, i) in enumerate(snapshot_indices(run)):
        ax = _axes3d(fig, 231 + k, f"{label}, t = {tr['t'][i]:.2f} s", _zmin(terrain))
        robot.set_state(data, tr["q"][i], np.zeros(robot.mj.nv))
        if terrain is not None:
            draw_terrain(ax, robot)
        draw_robot(ax, robot, data, hidden=_hidden(terrain, tr["t"][i]))
        draw_ground(ax, square, robot.contact_points(data), robot.com(data))
    fig.suptitle(f"{an_label(run)}: the robot at the start, the corners of the square and the "
                 f"end (true state)", fontsize=9)
    fig.tight_layout()
    path = out / f"robot_{_file_stem(run)}.png"
    fig.savefig(path, dpi=SNAPSHOT_DPI)
    plt.close(fig)
    return path


def an_label(run: an.RunData) -> str:
    return f"{run.name} ({run.run_info.get('controller', '?')}/" \
           f"{run.run_info.get('estimator', '?')})"


def _file_stem(run: an.RunData) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in run.name)


def frame_indices(t: np.ndarray, fps: float = GIF_FPS) -> np.ndarray:
    """Indices of the samples nearest to every 1/fps of sim time over t (sorted)."""
    times = np.arange(t[0], t[-1] + 1e-9, 1.0 / fps)
    return np.unique(np.searchsorted(t, times).clip(0, len(t) - 1))


def _palette(robot: RobotModel) -> Image.Image:
    """A fixed GIF palette: gray levels (the shaded robot, axes, text) and the exact colours
    of the overlays and the MJCF, so that a small orange dot keeps its colour (an adaptive
    palette spends every entry on the grays)."""
    from matplotlib.colors import to_rgb
    grays = [(v, v, v) for v in np.linspace(0.0, 1.0, GRAY_LEVELS)]
    named = [to_rgb(c) for c in (SQUARE_COLOR, SUPPORT_COLOR, COM_COLOR, "k")]
    mjcf = [tuple(c) for c in np.unique(robot.mj.geom_rgba[:, :3].round(3), axis=0)]
    colours = np.array(grays + named + mjcf)
    entries = (np.clip(colours, 0, 1) * 255).round().astype(np.uint8).ravel().tolist()
    img = Image.new("P", (1, 1))
    img.putpalette(entries + entries[-3:] * (256 - len(colours)))
    return img


def robot_animation(run: an.RunData, robot: RobotModel, out: Path, *,
                    fps: float = GIF_FPS) -> Path:
    """``robot_<run>.gif``: the robot over the run at ``fps`` frames per second of sim time
    (played at real speed), beside a top view of the square, the base path, the support
    triangle and the CoM projection."""
    tr = an.tracking(run)
    t, q = tr["t"], tr["q"]
    square = _square(run, tr["q_d"][0, 0:2])
    robot, terrain = _plant(run, robot)
    data = robot.make_data()
    zero = np.zeros(robot.mj.nv)
    com = an.com_path(robot, q)
    palette = _palette(robot)
    # One figure for every frame, drawn once without what moves; a frame restores that
    # background and draws only the robot, the overlays, the paths and the title over it
    # (issue 24: rebuilding and redrawing the axes, ticks and legend per frame was 6/7 of it).
    fig = plt.figure(figsize=(8.0, 4.0), dpi=GIF_DPI)
    indices = frame_indices(t, fps)
    ax = _axes3d(fig, 121, f"{an_label(run)}   t = {t[indices[-1]]:.1f} s", _zmin(terrain))
    if terrain is not None:  # (it does not move: in the background)
        draw_terrain(ax, robot)
    top = fig.add_subplot(122)
    sq = _closed(square) * 1e3
    top.plot(sq[:, 0], sq[:, 1], color=SQUARE_COLOR, lw=1, label="reference square")
    base_path, = top.plot([], [], "k-", lw=0.8, label="base path")
    support, = top.plot([], [], color=SUPPORT_COLOR, lw=1, label="support triangle")
    com_path, = top.plot([], [], color=COM_COLOR, lw=0.8)
    com_dot, = top.plot([], [], "o", color=COM_COLOR, ms=4, label="CoM projection")
    top.set(xlim=(-320, 320), ylim=(-320, 320), aspect="equal", xlabel="x (mm)",
            ylabel="y (mm)")
    top.tick_params(labelsize=6)
    legend = top.legend(fontsize=6, loc="upper right")
    fig.tight_layout()  # (with the longest title in place)
    moving_top = (base_path, support, com_path, com_dot, legend)
    for artist in (ax.title, *moving_top):
        artist.set_animated(True)  # left out of the background
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)
    frames = []
    for i in indices:
        fig.canvas.restore_region(background)
        before = set(ax.collections) | set(ax.lines)
        robot.set_state(data, q[i], zero)
        cp = robot.contact_points(data)
        draw_robot(ax, robot, data, hidden=_hidden(terrain, t[i]))
        draw_ground(ax, square, cp, com[i])
        moving = sorted((a for a in (*ax.collections, *ax.lines) if a not in before),
                        key=lambda a: a.get_zorder())  # (the axes' own order: zorder)
        for artist in moving:
            if hasattr(artist, "do_3d_projection"):  # (what Axes3D.draw does first)
                artist.do_3d_projection()
            ax.draw_artist(artist)
            artist.remove()
        ax.title.set_text(f"{an_label(run)}   t = {t[i]:.1f} s")
        ax.draw_artist(ax.title)
        tri = _closed(cp[:, 0:2]) * 1e3
        base_path.set_data(q[:i + 1, 0] * 1e3, q[:i + 1, 1] * 1e3)
        support.set_data(tri[:, 0], tri[:, 1])
        com_path.set_data(com[:i + 1, 0] * 1e3, com[:i + 1, 1] * 1e3)
        com_dot.set_data([com[i, 0] * 1e3], [com[i, 1] * 1e3])
        for artist in moving_top:
            top.draw_artist(artist)
        rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
        frames.append(Image.fromarray(rgb).quantize(palette=palette, dither=Image.Dither.NONE))
    plt.close(fig)
    path = out / f"robot_{_file_stem(run)}.gif"
    frames[0].save(path, save_all=True, append_images=frames[1:], optimize=True, loop=0,
                   duration=round(1000.0 / fps))
    return path


def robot_figures(runs: Sequence[an.RunData], robot: RobotModel, out: Path) -> list[Path]:
    """Snapshots and GIF of every run that has a true state."""
    paths = []
    for run in runs:
        if run.stream(topics.GROUND_TRUTH_STATE) is None:
            continue
        paths += [robot_snapshots(run, robot, out), robot_animation(run, robot, out)]
    return paths
