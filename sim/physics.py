"""Robot motion: a tracked differential drive on the trench floor.

Per physics step (default 200 Hz):

1. each track's speed follows its command within the acceleration limit;
2. ground speed = track speed x (1 - slip): slip from the floor (sand patches), a small base
   slip, skid losses when turning, and seeded random fluctuation;
3. the proposed pose is checked against the terrain and the obstacles: the body rests on the
   highest points under each track (front and rear halves), which gives z, pitch and roll; a rise
   or drop of more than ``max_step`` at the leading edge, or a tilt over ``max_slope_deg``, is
   *refused* (the robot stays put and the refusal is counted); a footprint point outside the
   walls or inside an obstacle whose height range overlaps (max_step, top_height] is a
   *collision*: the robot stops (tracks stall) and a new contact is counted;
4. z, pitch and roll pass a short first-order filter (suspension), and the IMU's specific force
   and body rates come from finite differences of the resulting 3D trajectory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from trenchbot.sim.geometry import raster_bilinear


@numba.njit(cache=True, fastmath=True)
def evaluate_pose(
    height: np.ndarray,
    clearance: np.ndarray,
    ox: float,
    oy: float,
    res: float,
    rects: np.ndarray,
    x: float,
    y: float,
    yaw: float,
    length: float,
    width: float,
    track_width: float,
    direction: float,
) -> tuple[float, float, float, float, bool, int]:
    """(z, roll, pitch, edge_rise, wall_hit, blocker index or -1) of the body at (x, y, yaw).

    ``edge_rise`` is the largest floor height change across the leading edge (|m|) in the
    direction of travel (``direction`` +1 forward, -1 backward, 0 none).
    """
    c = math.cos(yaw)
    s = math.sin(yaw)
    n = 11
    hl = length / 2
    zsum = 0.0
    pitch_sum = 0.0
    track_z = np.empty(2)
    xs = np.empty(n)
    hs = np.empty(n)
    hull = np.empty(n, dtype=np.int64)
    for side in range(2):
        ty = track_width / 2 if side == 0 else -track_width / 2
        for k in range(n):
            lx = -hl + length * k / (n - 1)
            xs[k] = lx
            hs[k] = raster_bilinear(height, ox, oy, res, x + c * lx - s * ty, y + s * lx + c * ty)
        # the track rests on the upper convex hull of the floor under it, on the hull edge below
        # its centre of gravity (x = 0): a rigid track bridging the profile
        m = 0
        for k in range(n):
            while m >= 2:
                i0 = hull[m - 2]
                i1 = hull[m - 1]
                cross = (xs[i1] - xs[i0]) * (hs[k] - hs[i0]) - (hs[i1] - hs[i0]) * (xs[k] - xs[i0])
                if cross >= 0.0:
                    m -= 1
                else:
                    break
            hull[m] = k
            m += 1
        slope = 0.0
        zc = hs[n // 2]
        for e in range(m - 1):
            a = hull[e]
            b = hull[e + 1]
            if xs[a] <= 0.0 <= xs[b]:
                slope = (hs[b] - hs[a]) / (xs[b] - xs[a])
                zc = hs[a] + slope * (0.0 - xs[a])
                if xs[b] == 0.0 and e + 2 < m:  # balanced on a hull vertex: average the two edges
                    b2 = hull[e + 2]
                    slope = 0.5 * (slope + (hs[b2] - hs[b]) / (xs[b2] - xs[b]))
                break
        track_z[side] = zc
        zsum += zc
        pitch_sum += -math.atan(slope)
    z = zsum / 2
    pitch = pitch_sum / 2
    roll = math.atan2(track_z[0] - track_z[1], track_width)
    # leading edge
    rise = 0.0
    if direction != 0.0:
        for side in range(3):
            ty = (side - 1) * track_width / 2
            edge = hl * direction
            a_x = edge + 0.03 * direction
            b_x = edge - 0.03 * direction
            ha = raster_bilinear(height, ox, oy, res, x + c * a_x - s * ty, y + s * a_x + c * ty)
            hb = raster_bilinear(height, ox, oy, res, x + c * b_x - s * ty, y + s * b_x + c * ty)
            rise = max(rise, abs(ha - hb))
    # walls: footprint perimeter against the clearance raster
    wall = False
    hw = width / 2
    m = 11
    for k in range(m):
        f = -1.0 + 2.0 * k / (m - 1)
        for lx, ly in ((f * hl, hw), (f * hl, -hw), (hl, f * hw), (-hl, f * hw)):
            wx = x + c * lx - s * ly
            wy = y + s * lx + c * ly
            if raster_bilinear(clearance, ox, oy, res, wx, wy) < 0.0:
                wall = True
    # obstacles: footprint rectangle against oriented rectangles (separating axis test)
    hit = -1
    reach = math.hypot(hl, hw)
    for i in range(rects.shape[0]):
        rx = rects[i, 0]
        ry = rects[i, 1]
        rhl = rects[i, 2]
        rhw = rects[i, 3]
        if (rx - x) ** 2 + (ry - y) ** 2 > (reach + math.hypot(rhl, rhw)) ** 2:
            continue
        ryaw = rects[i, 4]
        rc = math.cos(ryaw)
        rs = math.sin(ryaw)
        separated = False
        dx = rx - x
        dy = ry - y
        for axis in range(4):
            if axis == 0:
                axx, axy = c, s
            elif axis == 1:
                axx, axy = -s, c
            elif axis == 2:
                axx, axy = rc, rs
            else:
                axx, axy = -rs, rc
            ra = hl * abs(c * axx + s * axy) + hw * abs(-s * axx + c * axy)
            rb = rhl * abs(rc * axx + rs * axy) + rhw * abs(-rs * axx + rc * axy)
            if abs(dx * axx + dy * axy) > ra + rb:
                separated = True
                break
        if not separated:
            hit = i
            break
    return z, roll, pitch, rise, wall, hit


@dataclass(slots=True)
class MotionParams:
    length: float = 0.50
    width: float = 0.30
    track_width: float = 0.25
    max_step: float = 0.09
    max_slope_deg: float = 35.0
    top_height: float = 0.35
    max_track_speed: float = 0.6
    track_accel: float = 1.0  # m/s^2 per track
    base_slip: float = 0.02
    turn_slip: float = 0.10  # fraction of the kinematic yaw rate lost to skidding
    slip_noise: float = 0.02  # standard deviation of the slip fluctuation
    slip_tau: float = 0.5  # s, correlation time of the slip fluctuation
    suspension_tau: float = 0.08  # s


@dataclass(slots=True)
class RobotState:
    """Ground truth of the robot at one physics step."""

    t: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    v: float = 0.0  # ground speed, m/s forward
    w: float = 0.0  # yaw rate, rad/s
    track_left: float = 0.0  # track surface speeds, m/s
    track_right: float = 0.0
    enc_left: float = 0.0  # track distance, m (what the encoders count)
    enc_right: float = 0.0
    accel: tuple[float, float, float] = (0.0, 0.0, 9.80665)  # specific force, body frame
    gyro: tuple[float, float, float] = (0.0, 0.0, 0.0)  # body rates
    contact: bool = False
    water: float = 0.0

    def copy(self) -> RobotState:
        return RobotState(*(getattr(self, f) for f in self.__slots__))  # type: ignore[attr-defined]


def attitude_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@numba.njit(cache=True, fastmath=True)
def _rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    r = np.empty((3, 3))
    r[0, 0] = cy * cp
    r[0, 1] = cy * sp * sr - sy * cr
    r[0, 2] = cy * sp * cr + sy * sr
    r[1, 0] = sy * cp
    r[1, 1] = sy * sp * sr + cy * cr
    r[1, 2] = sy * sp * cr - cy * sr
    r[2, 0] = -sp
    r[2, 1] = cp * sr
    r[2, 2] = cp * cr
    return r


@numba.njit(cache=True, fastmath=True)
def imu_kinematics(
    prev_pos: np.ndarray, x: float, y: float, z: float, prev_rot: np.ndarray,
    roll: float, pitch: float, yaw: float, dt: float, gravity: float, have_history: bool,
) -> tuple[float, float, float, float, float, float]:
    """Specific force and body rates from the last three positions and two attitudes.

    Updates ``prev_pos`` (2 x 3: the two previous positions) and ``prev_rot`` in place.
    """
    r = _rotation(roll, pitch, yaw)
    if have_history:
        ax = (x - 2 * prev_pos[1, 0] + prev_pos[0, 0]) / (dt * dt)
        ay = (y - 2 * prev_pos[1, 1] + prev_pos[0, 1]) / (dt * dt)
        az = (z - 2 * prev_pos[1, 2] + prev_pos[0, 2]) / (dt * dt)
    else:
        ax = ay = az = 0.0
    az += gravity
    fx = r[0, 0] * ax + r[1, 0] * ay + r[2, 0] * az
    fy = r[0, 1] * ax + r[1, 1] * ay + r[2, 1] * az
    fz = r[0, 2] * ax + r[1, 2] * ay + r[2, 2] * az
    d = prev_rot.T @ r
    gx = (d[2, 1] - d[1, 2]) / (2 * dt)
    gy = (d[0, 2] - d[2, 0]) / (2 * dt)
    gz = (d[1, 0] - d[0, 1]) / (2 * dt)
    prev_pos[0, :] = prev_pos[1, :]
    prev_pos[1, 0] = x
    prev_pos[1, 1] = y
    prev_pos[1, 2] = z
    prev_rot[:, :] = r
    return fx, fy, fz, gx, gy, gz
