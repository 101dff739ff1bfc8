"""The stance UKF's steps, compiled (issue 24).

`tripod_estimator.estimator` spent more of each step in the Python between its compiled
pieces than in them. The functions here are the stance-specific parts of each step on the
stance state x [33], P [33 x 33] (layout `estimator.Sx`), between the sigma points
(`sigma_kernels.sigma_points`) and the corrections (`sigma_kernels.unscented_correction`,
`linear_correction`), which the estimator calls in turn:

- `predict_moments`: the stance dynamics of every sigma point under the mean's v̇ and the
  unscented transform plus Q, the linear rows of the model exactly (`predict_from`, the
  textbook transform of every propagated point, is the tests' reference);
- `encoder_h`: the leg angles and rates of every sigma point (`stance.stance_kinematics_rows`)
  and the arm;
- `imu_measurement`, `imu_h`: the sample's quaternion as roll, pitch, yaw, R of the
  orientation at the mean; orientation and body rates of every point;
- `base_pose_measurement`: the same conversion and R for the base pose.

Every step takes the 33-state layout or the 36-state one of uneven ground (issue 28: the
foot centres' heights learned, x[33:36], a random walk: `stance_dynamics`); the heights enter
the kinematics (the legs' angles and rates), nothing else, and the same compiled kernel
serves both (the shape decides; on 33 states the arithmetic is the one before issue 28).

Each is a leaf called from Python (none calls another of them: numba compiles a callee
again into every caller, and a cold cache then took a minute). Numba keys each cached kernel
on its own file: a change of `stance.stance_kinematics_rows` (issue 28: legs [3, 10], the
foot heights and the rolling radii apart) needs a change of this file for a cached build to
see it. IEEE arithmetic
(error_model "numpy"): a degenerate sigma point gives NaN, which the estimator's checks count,
never an exception. The numbers are those of the numpy steps to rounding
(`tests/test_step_kernels.py`, `tests/test_estimator_exactness.py`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from tripod_description.stance import stance_kinematics_rows
from tripod_description.stance_dynamics import propagate_kernel
from tripod_estimator.sigma_kernels import unscented_moments

IMU_WRAP = np.array([True, True, True, False, False, False])   # (roll, pitch, yaw, rates)
POSE_WRAP = np.array([False, False, False, True, True, True])  # (position, roll, pitch, yaw)
ENCODERS_WRAP = np.zeros(24, dtype=bool)


# --- prediction -----------------------------------------------------------------------------
@njit(cache=True, nogil=True, error_model="numpy")
def predict_from(sig, vdot, T, legs, Wm, Wc, Q):  # pragma: no cover - compiled
    """(x⁻, P⁻) = UT of the sigma points sig [2n+1 x 33] one period on under v̇ [9], + Q:
    every point through `stance_dynamics.propagate_kernel`, then `unscented_moments` (the
    textbook transform; `predict_moments` gives the same to rounding for less, and is what
    the estimator calls)."""
    Y = np.empty_like(sig)
    propagate_kernel(sig, vdot, T, legs, Y)
    return unscented_moments(Y, Wm, Wc, Q)


@njit(cache=True, nogil=True, error_model="numpy")
def predict_moments(sig, vdot, T, legs, Wm, Wc, P, Q):  # pragma: no cover - compiled
    """`predict_from` for scaled sigma points sig of (x = sig[0], P) (χ_{1+j} − x = u_j =
    −(χ_{1+half+j} − x), Wc equal but for the centre), using that step (2) of
    `stance_dynamics` is linear in x but for the feet: with y = F x + b + g(x), g only on the
    six foot rows (their rolling) and, on the others,

        c⁺ = c + T v + (T²/2)(v̇ + a),  v⁺ = v + T (v̇ + a),  a⁺ = a,

    the unscented transform of the linear rows is exact (Σ Wm χ = x, Σ Wc (χ − x)(χ − x)ᵀ
    = P): their mean is the centre's step and their covariance F P Fᵀ. Only the feet need
    the points: their mean, their covariance and their covariance with the rest,
    Σ_j W (F u_j)(g⁺_j − g⁻_j)ᵀ. The same numbers as the textbook transform to rounding (it
    differs from them by the digits it loses in χ − x̄, ~1e-12 relative for the base
    height), for a third of the arithmetic; no joint angle is computed. With the foot
    heights (n = 36, x[33:36]) those rows are linear too (h⁺ = h: rows of the identity in F),
    and enter the feet's rolling."""
    N, n = sig.shape
    half = (N - 1) // 2
    nh = n - 33  # 3 with the foot heights, else 0
    x = sig[0]
    # the feet after the step, for every point: rolling at the mid-period velocity
    v_mid = np.empty((N, 9))
    for i in range(N):
        for k in range(9):
            v0 = sig[i, 15 + k]
            v1 = v0 + T * (vdot[k] + sig[i, 24 + k])
            v_mid[i, k] = 0.5 * (v0 + v1)
    rates, rolling = np.empty((N, 9)), np.empty((N, 6))
    if nh == 0:  # (apart: the compiler then knows c's 15 columns, as before issue 28)
        c = np.empty((N, 15))
        for i in range(N):
            for k in range(15):
                c[i, k] = sig[i, k]
        stance_kinematics_rows(c, v_mid, legs, np.empty((0, 9)), rates, rolling)
    else:
        c = np.empty((N, 15 + nh))
        for i in range(N):
            for k in range(15):
                c[i, k] = sig[i, k]
            for k in range(nh):
                c[i, 15 + k] = sig[i, 33 + k]
        stance_kinematics_rows(c, v_mid, legs, np.empty((0, 9)), rates, rolling)
    feet = np.empty((N, 6))
    mean_feet = np.zeros(6)
    for i in range(N):
        w = Wm[i]
        for k in range(6):
            f = sig[i, 9 + k] + T * rolling[i, k]
            feet[i, k] = f
            mean_feet[k] += w * f
    for i in range(N):
        for k in range(6):
            feet[i, k] -= mean_feet[k]
    # the mean: the centre's step on the linear rows, the points' mean on the feet
    x_new = np.empty(n)
    for k in range(9):
        x_new[15 + k] = sig[0, 15 + k] + T * (vdot[k] + sig[0, 24 + k])
        x_new[24 + k] = sig[0, 24 + k]
        x_new[k] = sig[0, k] + T * v_mid[0, k]
    for k in range(6):
        x_new[9 + k] = mean_feet[k]
    for k in range(nh):
        x_new[33 + k] = sig[0, 33 + k]
    # F P Fᵀ on the linear rows (P read as its symmetric part): G = F P row by row, then
    # G Fᵀ column by column; rows and columns of F: c (0-8) + T·v + (T²/2)·a, v (15-23)
    # + T·a, a (24-32) and the foot heights (33-35) themselves
    h = 0.5 * T * T
    Ps = np.empty((n, n))
    for r in range(n):
        for c in range(n):
            Ps[r, c] = 0.5 * (P[r, c] + P[c, r])
    G = np.empty((n, n))
    for r in range(9):
        for c in range(n):
            G[r, c] = Ps[r, c] + T * Ps[15 + r, c] + h * Ps[24 + r, c]
    for r in range(15, 24):
        for c in range(n):
            G[r, c] = Ps[r, c] + T * Ps[r + 9, c]
    for r in range(24, n):
        for c in range(n):
            G[r, c] = Ps[r, c]
    P_new = np.empty((n, n))
    for r in range(n):
        if 9 <= r < 15:
            continue
        for c in range(9):
            P_new[r, c] = G[r, c] + T * G[r, 15 + c] + h * G[r, 24 + c]
        for c in range(15, 24):
            P_new[r, c] = G[r, c] + T * G[r, c + 9]
        for c in range(24, n):
            P_new[r, c] = G[r, c]
    # the feet: their covariance, and with the linear rows Σ_j W (F u_j)(g⁺ − g⁻)ᵀ
    for a in range(6):
        for b in range(a + 1):
            v = 0.0
            for i in range(N):
                v += Wc[i] * feet[i, a] * feet[i, b]
            P_new[9 + a, 9 + b] = v
            P_new[9 + b, 9 + a] = v
    w = Wc[1]
    Clf = np.zeros((6, n))  # [foot, row]
    u = np.empty(n)
    Fu = np.empty(n)
    D = np.empty(6)
    for j in range(half):
        zero = True
        for k in range(6):
            D[k] = w * (feet[1 + j, k] - feet[1 + half + j, k])
            zero = zero and D[k] == 0.0
        if zero:
            continue
        for r in range(n):
            u[r] = sig[1 + j, r] - x[r]
        for r in range(9):
            Fu[r] = u[r] + T * u[15 + r] + h * u[24 + r]
        for r in range(15, 24):
            Fu[r] = u[r] + T * u[r + 9]
        for r in range(24, n):
            Fu[r] = u[r]
        for k in range(6):
            d = D[k]
            for r in range(9):
                Clf[k, r] += Fu[r] * d
            for r in range(15, n):
                Clf[k, r] += Fu[r] * d
    for a in range(6):
        for r in range(9):
            P_new[9 + a, r] = Clf[a, r]
            P_new[r, 9 + a] = Clf[a, r]
        for r in range(15, n):
            P_new[9 + a, r] = Clf[a, r]
            P_new[r, 9 + a] = Clf[a, r]
    for r in range(n):
        for c in range(r + 1):
            v = 0.5 * (P_new[r, c] + P_new[c, r]) + 0.5 * (Q[r, c] + Q[c, r])
            P_new[r, c] = v
            P_new[c, r] = v
    return x_new, P_new


# --- encoders ---------------------------------------------------------------------------------
@njit(cache=True, nogil=True, error_model="numpy")
def encoder_h(sig, legs):  # pragma: no cover - compiled
    """[N, 24] = [leg angles, arm, leg rates, arm rates] of sigma points [N, 33] (or
    [N, 36], the foot heights last)."""
    n = sig.shape[0]
    nh = sig.shape[1] - 33
    c, v = np.empty((n, 15 + nh)), np.empty((n, 9))
    for i in range(n):
        for k in range(15):
            c[i, k] = sig[i, k]
        for k in range(nh):
            c[i, 15 + k] = sig[i, 33 + k]
        for k in range(9):
            v[i, k] = sig[i, 15 + k]
    angles, rates, rolling = np.empty((n, 9)), np.empty((n, 9)), np.empty((n, 6))
    stance_kinematics_rows(c, v, legs, angles, rates, rolling)
    Z = np.empty((n, 24))
    for i in range(n):
        for k in range(9):
            Z[i, k] = angles[i, k]
            Z[i, 12 + k] = rates[i, k]
        for k in range(3):
            Z[i, 9 + k] = sig[i, 6 + k]
            Z[i, 21 + k] = sig[i, 21 + k]
    return Z


# --- orientation ------------------------------------------------------------------------------
@njit(cache=True, nogil=True, error_model="numpy")
def rpy_from_quat(w, x, y, z):  # pragma: no cover - compiled
    """(roll, pitch, yaw) of a quaternion (w, x, y, z), normalized here (a zero or non-finite
    one gives NaN, which the caller counts as a non-finite sample): the closed form of
    `rotations.rpy_from_quat`."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (n > 0.0 and math.isfinite(n)):
        return math.nan, math.nan, math.nan
    w, x, y, z = w / n, x / n, y / n, z / n
    r02 = min(1.0, max(-1.0, 2.0 * (x * z + w * y)))
    return (math.atan2(-2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)), math.asin(r02),
            math.atan2(-2.0 * (x * y - w * z), 1.0 - 2.0 * (y * y + z * z)))


@njit(cache=True, nogil=True, error_model="numpy")
def orientation_noise_in_rpy(pitch, yaw, std_rad, out):  # pragma: no cover - compiled
    """out [3x3] = σ² E_b⁻¹ E_b⁻ᵀ at (pitch, yaw): `rotations.orientation_noise_in_rpy`."""
    cp, sp, cy, sy = math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    E = np.empty((3, 3))  # E_b⁻¹, `rotations.body_rate_matrix_inverse`
    E[0, 0], E[0, 1], E[0, 2] = cy / cp, -sy / cp, 0.0
    E[1, 0], E[1, 1], E[1, 2] = sy, cy, 0.0
    E[2, 0], E[2, 1], E[2, 2] = -sp * cy / cp, sp * sy / cp, 1.0
    s2 = std_rad ** 2
    for a in range(3):
        for b in range(3):
            v = 0.0
            for k in range(3):
                v += (s2 * E[a, k]) * E[b, k]
            out[a, b] = v


@njit(cache=True, nogil=True, error_model="numpy")
def imu_h(sig):  # pragma: no cover - compiled
    """[N, 6] = [rpy, body rates E_b(rpy)·d rpy/dt] of sigma points [N, 33]; a row with the
    centre's orientation and rates takes the centre's."""
    n = sig.shape[0]
    Z = np.empty((n, 6))
    for i in range(n):
        same = i > 0
        if same:
            for k in (3, 4, 5, 18, 19, 20):
                a, b = sig[i, k], sig[0, k]
                if not (a == b and (a != 0.0 or math.copysign(1.0, a) == math.copysign(1.0, b))):
                    same = False
                    break
        if same:
            for k in range(6):
                Z[i, k] = Z[0, k]
            continue
        p, yw = sig[i, 4], sig[i, 5]
        cp, sp, cy, sy = math.cos(p), math.sin(p), math.cos(yw), math.sin(yw)
        rd, pd, yd = sig[i, 18], sig[i, 19], sig[i, 20]
        Z[i, 0], Z[i, 1], Z[i, 2] = sig[i, 3], p, yw
        Z[i, 3] = cp * cy * rd + sy * pd
        Z[i, 4] = -cp * sy * rd + cy * pd
        Z[i, 5] = sp * rd + yd
    return Z


@njit(cache=True, nogil=True, error_model="numpy")
def imu_measurement(x, z_imu, orientation_std, gyro_std):  # pragma: no cover - compiled
    """(z [6] = [rpy of the quaternion, gyro], R [6x6]) of an IMU sample z_imu [10] =
    [quaternion w, x, y, z, gyro (3), accelerometer (3)] at the mean x."""
    z = np.empty(6)
    z[0], z[1], z[2] = rpy_from_quat(z_imu[0], z_imu[1], z_imu[2], z_imu[3])
    z[3], z[4], z[5] = z_imu[4], z_imu[5], z_imu[6]
    R = np.zeros((6, 6))
    orientation_noise_in_rpy(x[4], x[5], orientation_std, R[:3, :3])
    g2 = gyro_std ** 2
    for k in range(3, 6):
        R[k, k] = g2
    return z, R


# --- base pose ----------------------------------------------------------------------------------
@njit(cache=True, nogil=True, error_model="numpy")
def base_pose_measurement(x, z_pose, position_std, orientation_std):  # pragma: no cover
    """(z [6] = [position, rpy of the quaternion], R [6x6]) of a pose sample z_pose [7] =
    [position (3), quaternion w, x, y, z] at the mean x."""
    z = np.empty(6)
    z[0], z[1], z[2] = z_pose[0], z_pose[1], z_pose[2]
    z[3], z[4], z[5] = rpy_from_quat(z_pose[3], z_pose[4], z_pose[5], z_pose[6])
    R = np.zeros((6, 6))
    p2 = position_std ** 2
    for k in range(3):
        R[k, k] = p2
    orientation_noise_in_rpy(x[4], x[5], orientation_std, R[3:, 3:])
    return z, R
