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
def rect_hit(rects: np.ndarray, x: float, y: float, c: float, s: float, hl: float, hw: float) -> int:
    """Index of the first oriented rectangle the footprint (centre x, y; heading cos c, sin s) overlaps, or -1."""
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
    return hit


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
    hit = rect_hit(rects, x, y, c, s, hl, hw)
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


# state vector layout of :func:`step_batch` (one row per physics step)
T_, X, Y, Z, ROLL, PITCH, YAW, V, W, TL, TR, EL, ER, AX, AY, AZ, GX, GY, GZ, CONTACT, WATER = range(21)
STATE_SIZE = 21
EVENT_WALL, EVENT_OBSTACLE, EVENT_STEP, EVENT_SLOPE = 1, 2, 3, 4


@numba.njit(cache=True, fastmath=True)
def step_batch(
    state: np.ndarray, aux: np.ndarray, params: np.ndarray, cmd_left: float, cmd_right: float,
    step0: int, n: int, dt: float, normals: np.ndarray,
    height: np.ndarray, clearance: np.ndarray, slip_layer: np.ndarray, water_layer: np.ndarray,
    ox: float, oy: float, res: float, rects: np.ndarray, moving: np.ndarray,
    prev_pos: np.ndarray, prev_rot: np.ndarray, rows: np.ndarray, events: np.ndarray,
) -> tuple[int, float, float]:
    """``n`` physics steps from ``state`` (updated in place); row k of ``rows`` is the state after step k.

    ``aux`` = [slip_ou, armed, contact_x, contact_y, contact_yaw]; ``params`` = [track_accel, slip_tau,
    slip_noise, base_slip, turn_slip, track_width, max_step, max_slope_rad, suspension_tau, length,
    width, gravity]; ``moving[k]`` are the moving obstacles' rectangles at step k. Events (collision,
    refusal) go to ``events`` as (kind, t, x, y). Returns (number of events, blocked s, distance m).
    """
    track_accel, slip_tau, slip_noise, base_slip, turn_slip, track_width = params[0], params[1], params[2], params[3], params[4], params[5]
    max_step, max_slope, suspension_tau, length, width, gravity = params[6], params[7], params[8], params[9], params[10], params[11]
    n_events = 0
    blocked = 0.0
    distance = 0.0
    dv = track_accel * dt
    a_filter = dt / (suspension_tau + dt) if suspension_tau > 0 else 1.0
    for k in range(n):
        t_new = (step0 + k + 1) * dt
        sx, sy, sz, sroll, spitch, syaw = state[X], state[Y], state[Z], state[ROLL], state[PITCH], state[YAW]
        left = state[TL] + min(dv, max(-dv, cmd_left - state[TL]))
        right = state[TR] + min(dv, max(-dv, cmd_right - state[TR]))
        floor_slip = raster_bilinear(slip_layer, ox, oy, res, sx, sy)
        if slip_noise > 0:
            kk = dt / slip_tau
            aux[0] += -aux[0] * kk + slip_noise * math.sqrt(2 * kk) * normals[k]
        slip = min(0.9, max(0.0, base_slip + floor_slip + aux[0] * (0.5 + floor_slip * 5)))
        v = (left + right) / 2 * (1 - slip)
        w = (right - left) / track_width * (1 - min(0.9, turn_slip + slip))
        yaw_mid = syaw + w * dt / 2
        horizontal = v * dt * math.cos(spitch)
        nx = sx + horizontal * math.cos(yaw_mid)
        ny = sy + horizontal * math.sin(yaw_mid)
        nyaw = syaw + w * dt
        direction = 1.0 if v > 1e-6 else (-1.0 if v < -1e-6 else 0.0)
        enc_l = state[EL] + left * dt
        enc_r = state[ER] + right * dt
        contact = False
        z, roll, pitch = sz, sroll, spitch
        if abs(v) > 1e-9 or abs(w) > 1e-9:
            z, roll, pitch, rise, wall, hit = evaluate_pose(
                height, clearance, ox, oy, res, rects, nx, ny, nyaw, length, width, track_width, direction
            )
            if not wall and hit < 0 and moving.shape[1] > 0:
                hit = rect_hit(moving[k], nx, ny, math.cos(nyaw), math.sin(nyaw), length / 2, width / 2)
            kind = 0
            if wall or hit >= 0:
                kind = EVENT_WALL if wall else EVENT_OBSTACLE
            elif rise > max_step:
                kind = EVENT_STEP
            elif abs(pitch) > max_slope or abs(roll) > max_slope:
                kind = EVENT_SLOPE
            if kind != 0:
                contact = True
                if aux[1] > 0.5:
                    aux[1] = 0.0
                    aux[2], aux[3], aux[4] = sx, sy, syaw
                    events[n_events, 0] = kind
                    events[n_events, 1] = t_new
                    events[n_events, 2] = sx
                    events[n_events, 3] = sy
                    n_events += 1
                left = 0.0
                right = 0.0
                enc_l = state[EL]
                enc_r = state[ER]
                nx, ny, nyaw, v, w = sx, sy, syaw, 0.0, 0.0
                z, roll, pitch = sz, sroll, spitch
        if contact:
            blocked += dt
        elif aux[1] < 0.5:
            dyaw = (nyaw - aux[4] + math.pi) % (2 * math.pi) - math.pi
            if math.hypot(nx - aux[2], ny - aux[3]) > 0.02 or abs(dyaw) > math.radians(3):
                aux[1] = 1.0
        fz = sz + a_filter * (z - sz)
        froll = sroll + a_filter * (roll - sroll)
        fpitch = spitch + a_filter * (pitch - spitch)
        fbx, fby, fbz, gx, gy, gz = imu_kinematics(prev_pos, nx, ny, fz, prev_rot, froll, fpitch, nyaw, dt, gravity,
                                                    step0 + k >= 1)
        distance += math.hypot(nx - sx, ny - sy)
        state[T_] = t_new
        state[X] = nx
        state[Y] = ny
        state[Z] = fz
        state[ROLL] = froll
        state[PITCH] = fpitch
        state[YAW] = math.atan2(math.sin(nyaw), math.cos(nyaw))
        state[V] = v
        state[W] = w
        state[TL] = left
        state[TR] = right
        state[EL] = enc_l
        state[ER] = enc_r
        state[AX] = fbx
        state[AY] = fby
        state[AZ] = fbz
        state[GX] = gx
        state[GY] = gy
        state[GZ] = gz
        state[CONTACT] = 1.0 if contact else 0.0
        state[WATER] = raster_bilinear(water_layer, ox, oy, res, nx, ny)
        rows[k, :] = state
    return n_events, blocked, distance
