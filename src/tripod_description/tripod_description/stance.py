r"""The robot standing on its three feet: stance coordinates and generalized coordinates, batched.

With the three sphere feet on flat ground the robot has fewer degrees of freedom than its 18
coordinates (DESIGN.md section 4): its configuration is the base pose (6), the arm (3) and
where the feet stand, the horizontal position of each foot centre (6; its height is the foot
radius r); its velocity is the base's (6) and the arm's (3), because rolling without slipping
fixes every leg joint rate. The feet move only by rolling (and by the plant's slow slip).

    stance position  c = [p_b (3), rpy (3), arm (3), foot centres x, y (3 x 2)]   (15)
    stance velocity  v = [ṗ_b (3), d rpy/dt (3), arm rates (3)]                    (9)

On uneven ground the feet are 3-D landmarks (issue 28): c may carry the three foot centres'
heights after its 15 entries, c = [..., foot centre heights (3)] (18); without them the
heights are the kinematics' constants (``foot_heights``). The heights do not change by rolling
(the ground is taken level under each foot), so the rates need no more than their values.

`StanceKinematics` maps both ways for a batch of N states at once (the UKF pushes all its
sigma points through it every period):

- leg joint angles: the analytic leg inverse kinematics of each foot centre f_i = Rᵀ(c_i − p_b)
  in the base frame (`LegGeometry.ik` without its limit check);
- leg joint rates: the contact point of leg i, as a point of the shank, does not move
  (J_c q̇ = 0 of `RobotModel.contact_jacobian`, written per leg in the base frame):

  .. math:: K_i \dot\theta_i = -\left(R^T\dot p_b + \omega_b \times (f_i - r\hat z_b)\right),
            \qquad K_i = \partial f_i/\partial\theta + r\,[\hat z_b]_\times W_i

  with ω_b the base's angular velocity (base frame), ẑ_b = Rᵀẑ the ground normal in the base
  frame and W_i the joint axes. In the leg's yawed frame (rotated by ψ = yaw0 + hip yaw) K_i
  has a single entry in its second row, so the hip yaw rate comes first and the pitch and
  knee rates from a 2 x 2 system;
- the rolling of the foot centres: ċ_i = r ω_shank,i × ẑ.

Rotations are R = Rx(roll) Ry(pitch) Rz(yaw), as the MJCF composes the base hinges. The
per-point arithmetic is compiled with numba: numpy on a batch of 67 short vectors costs about
250 us in call overhead alone, the compiled loop a few microseconds (bench/estimator.py).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from tripod_description.robot_model import ARM, BASE, NQ, RobotModel

NC = 15  # stance position coordinates
NV = 9   # stance velocities
NH = 3   # the foot centres' heights, when learned: c's columns NC to NC + NH
FEET = slice(9, 15)  # foot centre x, y in c, leg 1 first
HEIGHTS = slice(NC, NC + NH)  # foot centre heights in c [18] (the 3-D landmarks)
C_ARM = slice(6, 9)
V_ARM = slice(6, 9)
# legs [3] x (hip x, y, z, cos yaw0, sin yaw0, l0, l1, l2, foot centre height, rolling
# radius) in `stance_kinematics_rows`' constant table
_HX, _HY, _HZ, _CY0, _SY0, _L0, _L1, _L2, _H, _R = range(10)


@njit(cache=True, nogil=True, error_model="numpy")
def stance_kinematics_rows(c, v, legs, angles, rates, rolling):  # pragma: no cover - compiled
    """For each state n: if angles has rows, leg angles [n, 9]; if v has rows, leg rates
    [n, 9] and rolling [n, 6]. c [N, 15] or [N, 18]; v [N, 9] or [0, 9]; angles [N, 9] or
    [0, 9]; legs [3, 10] constants (the last two the height of the foot centre and the
    rolling radius r: the contact point is r below the centre; on flat ground the two are one
    number, the centre's height above z = 0). With 18 columns c's last three are the foot
    centres' heights (the feet as 3-D landmarks, issue 28) and the table's heights are not
    read. (What is computed follows from the arrays' shapes, not from flags: a constant flag
    would make numba compile the kernel once for each of its values; the arrays' types are
    the same for 15 and 18 columns, so one compiled kernel serves both.)

    A row that reads the same inputs as row 0, bit for bit, gets row 0's outputs without
    computing them again: the UKF's sigma points along the directions no leg depends on
    (the arm, the unmodelled acceleration: a third of them) equal the mean where the legs
    look. The rates take the sine and cosine of the pitch angles from the triangle that
    gives them (no trigonometric call), the pitch from one atan2 of them: the same numbers
    to rounding (the 67 sigma points of an encoder update: 30 -> 16 µs)."""
    with_rates = v.shape[0] > 0
    with_angles = angles.shape[0] > 0
    trig, trig0 = np.empty(6), np.empty(6)  # cos, sin of roll, pitch, yaw: this row's, row 0's
    # the bits of the inputs (== alone would equate 0.0 and -0.0): the base pose, the foot
    # centres and, with rates, the base velocity (the arm enters no leg's kinematics)
    c_bits, v_bits = c.view(np.int64), v.view(np.int64)
    learned = c.shape[1] > 15  # the foot heights in c (columns 15-17), else the table's
    for n in range(c.shape[0]):
        same = n > 0
        for k in range(15):
            if same and (k < 6 or k >= 9) and c_bits[n, k] != c_bits[0, k]:
                same = False
        for k in range(15, c.shape[1]):  # (a loop apart: the 15 above stay unrolled)
            if same and c_bits[n, k] != c_bits[0, k]:
                same = False
        if with_rates:
            for k in range(6):
                if same and v_bits[n, k] != v_bits[0, k]:
                    same = False
        if same:
            for k in range(9):
                if with_angles:
                    angles[n, k] = angles[0, k]
                if with_rates:
                    rates[n, k] = rates[0, k]
            if with_rates:
                for k in range(6):
                    rolling[n, k] = rolling[0, k]
            continue
        px, py, pz = c[n, 0], c[n, 1], c[n, 2]
        if n == 0 or c_bits[n, 3] != c_bits[0, 3] or c_bits[n, 4] != c_bits[0, 4] \
                or c_bits[n, 5] != c_bits[0, 5]:
            # (else: row 0's orientation, its sines and cosines kept in trig0)
            trig[0], trig[1] = math.cos(c[n, 3]), math.sin(c[n, 3])
            trig[2], trig[3] = math.cos(c[n, 4]), math.sin(c[n, 4])
            trig[4], trig[5] = math.cos(c[n, 5]), math.sin(c[n, 5])
            if n == 0:
                for k in range(6):
                    trig0[k] = trig[k]
            cr, sr, cp, sp, cy, sy = trig[0], trig[1], trig[2], trig[3], trig[4], trig[5]
        else:
            cr, sr, cp, sp, cy, sy = trig0[0], trig0[1], trig0[2], trig0[3], trig0[4], trig0[5]
        # R = Rx Ry Rz
        r00, r01, r02 = cp * cy, -cp * sy, sp
        r10, r11, r12 = sr * sp * cy + cr * sy, cr * cy - sr * sp * sy, -sr * cp
        r20, r21, r22 = sr * sy - cr * sp * cy, cr * sp * sy + sr * cy, cr * cp
        bvx = bvy = bvz = wx = wy = wz = 0.0
        if with_rates:
            # base-frame velocity Rᵀ ṗ and angular velocity E_b(rpy) d(rpy)/dt
            vx, vy, vz = v[n, 0], v[n, 1], v[n, 2]
            bvx = r00 * vx + r10 * vy + r20 * vz
            bvy = r01 * vx + r11 * vy + r21 * vz
            bvz = r02 * vx + r12 * vy + r22 * vz
            rd, pd, yd = v[n, 3], v[n, 4], v[n, 5]
            wx, wy, wz = cp * cy * rd + sy * pd, -cp * sy * rd + cy * pd, sp * rd + yd
        for i in range(3):
            r = legs[i, _R]
            height = legs[i, _H]
            if learned:
                height = c[n, 15 + i]
            dx, dy, dz = c[n, 9 + 2 * i] - px, c[n, 10 + 2 * i] - py, height - pz
            # foot centre in the base frame, f = Rᵀ d
            fx = r00 * dx + r10 * dy + r20 * dz
            fy = r01 * dx + r11 * dy + r21 * dz
            fz = r02 * dx + r12 * dy + r22 * dz
            lx, ly, lz = fx - legs[i, _HX], fy - legs[i, _HY], fz - legs[i, _HZ]
            radial = math.sqrt(lx * lx + ly * ly)    # from the hip yaw axis
            inv = 1.0 / radial
            cpsi, spsi = lx * inv, ly * inv           # ψ = yaw0 + hip yaw
            l1, l2 = legs[i, _L1], legs[i, _L2]
            rho = radial - legs[i, _L0]               # from the hip pitch axis
            reach2 = rho * rho + lz * lz
            ck = (reach2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
            ck = min(1.0, max(-1.0, ck))
            sk = math.sqrt(1.0 - ck * ck)
            # pitch = α + β, α = atan2(lz, ρ), β = atan2(l2 sk, l1 + l2 ck) (knee γ: cos ck,
            # sin sk): cos and sin of α + β and α + β − γ by the angle sums
            h_a = math.sqrt(reach2)
            if h_a > 0.0:
                inv = 1.0 / h_a
                ca, sa = rho * inv, lz * inv
            else:
                ca, sa = 1.0, 0.0
            u1, u2 = l1 + l2 * ck, l2 * sk
            h_b = math.sqrt(u1 * u1 + u2 * u2)
            if h_b > 0.0:
                inv = 1.0 / h_b
                cbeta, sbeta = u1 * inv, u2 * inv
            else:
                cbeta, sbeta = 1.0, 0.0
            cb, sb = ca * cbeta - sa * sbeta, sa * cbeta + ca * sbeta
            if with_angles:
                yaw = math.atan2(spsi * legs[i, _CY0] - cpsi * legs[i, _SY0],
                                 cpsi * legs[i, _CY0] + spsi * legs[i, _SY0])
                knee = math.acos(ck)
                # α + β lies in (−π, 2π]: above π (α > 0 and sin(α + β) < 0) atan2 returns
                # it less 2π
                pitch = math.atan2(sb, cb)
                if sb < 0.0 and (sa > 0.0 or (sa == 0.0 and ca < 0.0)):
                    pitch += 2.0 * math.pi
                angles[n, 3 * i], angles[n, 3 * i + 1], angles[n, 3 * i + 2] = \
                    yaw, pitch, knee
            if not with_rates:
                continue
            cbg, sbg = cb * ck + sb * sk, sb * ck - cb * sk
            # K θ̇ = u, u = −(Rᵀṗ + ω_b × (f − r ẑ_b)), ẑ_b = (r20, r21, r22)
            ax, ay, az = fx - r * r20, fy - r * r21, fz - r * r22
            ux = -(bvx + wy * az - wz * ay)
            uy = -(bvy + wz * ax - wx * az)
            uz = -(bvz + wx * ay - wy * ax)
            # into the leg's yawed frame: u' = Rz(ψ)ᵀ u, n = Rz(ψ)ᵀ ẑ_b
            ulx, uly = cpsi * ux + spsi * uy, cpsi * uy - spsi * ux
            nx, ny, nz = cpsi * r20 + spsi * r21, cpsi * r21 - spsi * r20, r22
            drho_b, dz_b = -l1 * sb - l2 * sbg, l1 * cb + l2 * cbg
            drho_g, dz_g = l2 * sbg, -l2 * cbg
            # K' = [[r n_y, ρ_β + r n_z, ρ_γ − r n_z], [ρ − r n_x, 0, 0],
            #       [0, z_β − r n_x, z_γ + r n_x]]   (ρ the distance from the yaw axis)
            rate_yaw = uly / (radial - r * nx)
            k11, k12 = drho_b + r * nz, drho_g - r * nz
            k21, k22 = dz_b - r * nx, dz_g + r * nx
            b1, b2 = ulx - r * ny * rate_yaw, uz
            inv = 1.0 / (k11 * k22 - k12 * k21)
            rate_pitch = (b1 * k22 - k12 * b2) * inv
            rate_knee = (k11 * b2 - k21 * b1) * inv
            rates[n, 3 * i], rates[n, 3 * i + 1], rates[n, 3 * i + 2] = \
                rate_yaw, rate_pitch, rate_knee
            # shank angular velocity ω_b + θ̇_yaw ẑ + (θ̇_knee − θ̇_pitch) Rz(ψ) ŷ, in the world
            bend = rate_knee - rate_pitch
            sx, sy_, sz = wx - spsi * bend, wy + cpsi * bend, wz + rate_yaw
            wsx = r00 * sx + r01 * sy_ + r02 * sz
            wsy = r10 * sx + r11 * sy_ + r12 * sz
            rolling[n, 2 * i], rolling[n, 2 * i + 1] = r * wsy, -r * wsx  # ċ = r ω × ẑ


stance_kinematics_kernel = stance_kinematics_rows  # (its name before issue 24)


@njit(cache=True, nogil=True, error_model="numpy")
def generalized_kernel(c, v, legs, q, qd):  # pragma: no cover - compiled
    """q [N, 18], q̇ [N, 18] of stance states c [N, 15] (or [N, 18] with the foot heights),
    v [N, 9] (`StanceKinematics.generalized`)."""
    n = c.shape[0]
    angles, rates, rolling = np.empty((n, 9)), np.empty((n, 9)), np.empty((n, 6))
    stance_kinematics_rows(c, v, legs, angles, rates, rolling)
    for i in range(n):
        for k in range(6):
            q[i, k], qd[i, k] = c[i, k], v[i, k]
        for k in range(9):
            q[i, 6 + k], qd[i, 6 + k] = angles[i, k], rates[i, k]
        for k in range(3):
            q[i, 15 + k], qd[i, 15 + k] = c[i, 6 + k], v[i, 6 + k]


class StanceKinematics:
    """Batched maps between stance coordinates (c, v) and generalized coordinates (q, q̇).

    Built once from a `RobotModel` (leg dimensions and foot radius read from the MJCF);
    every method takes and returns [N, ...] float64 arrays (a single state may be given as a
    vector) and never raises: a foot target out of reach is clipped to the straight or
    folded knee (a sigma point far in a tail may ask for it; a standing robot never does).

    ``foot_heights`` [3]: the height of each foot centre (world z), by default the foot
    radius; a soft contact lets a loaded sphere sink a little (`standing_foot_heights`),
    and where the plant's feet stand is where the kinematics must put them.
    ``ground_heights`` [3] (default 0): the ground under each foot (issue 28, uneven
    terrain), so that each foot rolls with the radius foot height − ground height (on flat
    ground the foot height itself, bit for bit). The ground is taken level under each foot:
    on a slope s the contact point is off by r sin s (2.6 mm at 10 degrees) and a foot's
    rolling by that share of its rate. A c of 18 columns carries its own foot heights (the
    feet as 3-D landmarks, the estimator's learned heights): ``foot_heights`` is then not
    used, and each foot rolls with the table's radius, ``foot_heights − ground_heights``
    (the foot's radius less its sink: it does not change when the foot's ground is learned
    to be a little higher or lower).
    """

    def __init__(self, robot: RobotModel, foot_heights=None, ground_heights=None):
        self._robot = robot
        self.r = float(robot.foot_radius)
        heights = np.full(3, self.r) if foot_heights is None else \
            np.asarray(foot_heights, dtype=np.float64).reshape(3)
        ground = np.zeros(3) if ground_heights is None else \
            np.asarray(ground_heights, dtype=np.float64).reshape(3)
        self.foot_heights = heights
        self.ground_heights = ground
        # the compiled kernel's constant table (`stance_kinematics_rows`)
        self.legs = np.array([[g.hip[0], g.hip[1], g.hip[2], np.cos(g.yaw0), np.sin(g.yaw0),
                                g.l0, g.l1, g.l2, h, h - z]
                               for g, h, z in zip(robot.legs, heights, ground)])
        self._no_v = np.zeros((0, NV))

    def with_foot_heights(self, foot_heights) -> "StanceKinematics":
        """The same robot on the same ground with its feet at other heights [3] (a state's
        own, from FK)."""
        return StanceKinematics(self._robot, foot_heights, self.ground_heights)

    def kinematics(self, c, v=None):
        """(leg angles [N, 9], leg rates [N, 9] or None, rolling ċ_xy [N, 6] or None)."""
        c = np.ascontiguousarray(np.atleast_2d(c), dtype=np.float64)
        n = c.shape[0]
        angles = np.empty((n, 9))
        if v is None:
            stance_kinematics_rows(c, self._no_v, self.legs, angles, angles, angles)
            return angles, None, None
        v = np.ascontiguousarray(np.atleast_2d(v), dtype=np.float64)
        if v.shape != (n, NV):
            raise ValueError(f"v: expected shape ({n}, {NV}), got {v.shape}")
        rates, rolling = np.empty((n, 9)), np.empty((n, 6))
        stance_kinematics_rows(c, v, self.legs, angles, rates, rolling)
        return angles, rates, rolling

    def leg_angles(self, c) -> np.ndarray:
        """[N, 9] leg joint angles (legs 1-3: hip yaw, hip pitch, knee), knee bent down."""
        return self.kinematics(c)[0]

    def leg_rates(self, c, v):
        """(leg joint rates [N, 9] that keep every contact point still, rolling of the foot
        centres ċ_xy [N, 6]) for stance positions c [N, 15] and velocities v [N, 9]."""
        _, rates, rolling = self.kinematics(c, v)
        return rates, rolling

    def foot_centres(self, c) -> np.ndarray:
        """[N, 3, 3] world foot centres from stance positions c [N, 15] (z: the foot heights)
        or [N, 18] (z: c's own)."""
        c = np.atleast_2d(c)
        out = np.empty((len(c), 3, 3))
        out[:, :, 2] = c[:, HEIGHTS] if c.shape[1] > NC else self.foot_heights
        out[:, :, :2] = c[:, FEET].reshape(-1, 3, 2)
        return out

    def generalized(self, c, v):
        """(q [N, 18], q̇ [N, 18]) of stance states (c [N, 15] or [N, 18], v [N, 9])."""
        c = np.ascontiguousarray(np.atleast_2d(c), dtype=np.float64)
        v = np.ascontiguousarray(np.atleast_2d(v), dtype=np.float64)
        if v.shape != (c.shape[0], NV) or c.shape[1] not in (NC, NC + NH):
            raise ValueError(f"c [N, {NC} or {NC + NH}] and v [N, {NV}] expected, got "
                             f"{c.shape}, {v.shape}")
        q, qd = np.empty((len(c), NQ)), np.empty((len(c), NQ))
        generalized_kernel(c, v, self.legs, q, qd)
        return q, qd

    def stance_of(self, q, qd):
        """(c [N, 15], v [N, 9]) of generalized states: the feet where the leg kinematics put
        them (the inverse of `generalized` for states that satisfy the contacts)."""
        q, qd = np.atleast_2d(q), np.atleast_2d(qd)
        c = np.empty((len(q), NC))
        c[:, 0:6], c[:, C_ARM] = q[:, BASE], q[:, ARM]
        for n in range(len(q)):
            c[n, FEET] = self._robot.feet_fk(q[n])[:, :2].ravel()
        v = np.concatenate([qd[:, BASE], qd[:, ARM]], axis=1)
        return c, v


def base_pose_from_feet(robot: RobotModel, foot_centres, joint_angles) -> np.ndarray:
    """[6] base pose (x, y, z, roll, pitch, yaw) that puts the foot centres where the legs'
    joint angles [12, ACTUATED order] say, relative to the base, on the world points
    ``foot_centres`` [3x3]: the rigid fit of the three points (Kabsch, least squares; exact
    when the points are consistent). Where a standing robot is when only its feet and its
    encoders are known (the estimator re-initializing without motion capture)."""
    q = np.zeros(NQ)
    q[6:] = np.asarray(joint_angles, dtype=np.float64).reshape(12)
    p_base = robot.feet_fk(q)                     # base at the origin, not rotated
    w = np.asarray(foot_centres, dtype=np.float64).reshape(3, 3)
    pc, wc = p_base.mean(axis=0), w.mean(axis=0)
    u, _, vt = np.linalg.svd((w - wc).T @ (p_base - pc))
    R = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt  # a rotation, not a reflection
    t = wc - R @ pc
    # R = Rx(roll) Ry(pitch) Rz(yaw) (geometry.rpy_matrix): R02 = sin(pitch)
    rpy = np.array([math.atan2(-R[1, 2], R[2, 2]), math.asin(np.clip(R[0, 2], -1.0, 1.0)),
                    math.atan2(-R[0, 1], R[0, 0])])
    return np.concatenate([t, rpy])


def ground_under_feet(robot: RobotModel, q_start) -> np.ndarray:
    """[3] the ground height under each foot as a robot standing at ``q_start`` [18] knows it
    (issue 28): its feet stand as the stance keyframe's touch the ground z = 0, so each
    foot's ground is where its centre is above the keyframe's (exactly 0 at the keyframe)."""
    return robot.feet_fk(q_start)[:, 2] - robot.feet_fk(robot.stance_q())[:, 2]


def standing_foot_heights(robot: RobotModel, *, settle_s: float = 0.4) -> np.ndarray:
    """[3] foot centre heights of ``robot`` standing at its stance keyframe on MuJoCo's soft
    contacts (under a stiff joint PD hold for ``settle_s``): the loaded spheres sink a fraction
    of a millimetre (0.4 mm for the nominal robot), which the stance kinematics must know
    not to see the base that much too high."""
    import mujoco

    d = robot.make_data()
    mujoco.mj_resetDataKeyframe(robot.mj, d, robot.mj.key("stance").id)
    q_hold = robot.stance_q()[6:]
    for _ in range(int(round(settle_s / robot.mj.opt.timestep))):
        d.ctrl[:] = 80.0 * (q_hold - d.qpos[6:]) - 2.0 * d.qvel[6:]
        mujoco.mj_step(robot.mj, d)
    mujoco.mj_kinematics(robot.mj, d)
    return np.array([d.site_xpos[site][2] for site, _ in robot.feet])
