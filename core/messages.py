"""Typed messages that flow between devices, perception, SLAM, planners and controllers.

Per-scan data are plain slotted dataclasses holding numpy arrays: cheap to build, cheap to pass.
Configuration is pydantic's job, not theirs.

Conventions (REP-103 / REP-105): SI units, x forward, y left, z up, angles in radians,
counter-clockwise positive yaw. ``frame_id`` names the frame a message is expressed in
(``map``, ``odom``, ``base_link``, ``laser``, ``imu``, ``camera_depth``...). Time stamps are
seconds as float on the runtime's clock (simulated or wall).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
Float32Array = npt.NDArray[np.float32]
Int8Array = npt.NDArray[np.int8]


# --------------------------------------------------------------------------- geometry


@dataclass(slots=True, frozen=True)
class Pose2D:
    """A planar pose: position (m) and heading (rad, counter-clockwise from +x)."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    def compose(self, other: Pose2D) -> Pose2D:
        """``self * other``: ``other`` expressed in this pose's frame, moved to the parent frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2D(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            wrap_angle(self.yaw + other.yaw),
        )

    def inverse(self) -> Pose2D:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2D(-c * self.x - s * self.y, s * self.x - c * self.y, wrap_angle(-self.yaw))

    def between(self, other: Pose2D) -> Pose2D:
        """The motion from this pose to ``other``, in this pose's frame (``self^-1 * other``)."""
        return self.inverse().compose(other)

    def as_matrix(self) -> FloatArray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, -s, self.x], [s, c, self.y], [0.0, 0.0, 1.0]])

    def distance_to(self, other: Pose2D) -> float:
        return math.hypot(other.x - self.x, other.y - self.y)


def wrap_angle(angle: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(slots=True, frozen=True)
class Attitude:
    """3D attitude as roll, pitch, yaw (rad), intrinsic Z-Y-X (yaw, then pitch, then roll).

    Positive pitch tilts the nose *down* (REP-103: rotation about +y).
    """

    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0

    def as_matrix(self) -> FloatArray:
        cr, sr = math.cos(self.roll), math.sin(self.roll)
        cp, sp = math.cos(self.pitch), math.sin(self.pitch)
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        return np.array(
            [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ]
        )

    def as_quaternion(self) -> tuple[float, float, float, float]:
        """(x, y, z, w), as in geometry_msgs/Quaternion."""
        cr, sr = math.cos(self.roll / 2), math.sin(self.roll / 2)
        cp, sp = math.cos(self.pitch / 2), math.sin(self.pitch / 2)
        cy, sy = math.cos(self.yaw / 2), math.sin(self.yaw / 2)
        return (
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        )

    @staticmethod
    def from_quaternion(x: float, y: float, z: float, w: float) -> Attitude:
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        return Attitude(roll, pitch, yaw)


@dataclass(slots=True, frozen=True)
class Transform3D:
    """A rigid mounting transform (sensor frame -> parent frame): translation (m) and attitude."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    attitude: Attitude = field(default_factory=Attitude)

    def as_matrix(self) -> FloatArray:
        m = np.eye(4)
        m[:3, :3] = self.attitude.as_matrix()
        m[:3, 3] = (self.x, self.y, self.z)
        return m


# --------------------------------------------------------------------------- header

#: Frame id of ground-truth poses (simulator, evaluation). The runtime delivers messages in this
#: frame to observers only: no perception, SLAM or navigation plugin ever sees them.
GROUND_TRUTH_FRAME = "ground_truth"


@dataclass(slots=True, frozen=True)
class Header:
    """Stamp (s, runtime clock) and the frame the data are expressed in."""

    stamp: float
    frame_id: str


# --------------------------------------------------------------------------- sensor data


@dataclass(slots=True)
class LaserScan:
    """A planar range scan, with the fields of sensor_msgs/LaserScan.

    Beam ``i`` points at ``angle_min + i * angle_increment`` (counter-clockwise, REP-103).
    Invalid beams hold ``nan`` or a value outside [range_min, range_max]; ``valid_mask`` tells.
    ``time_increment`` is the time between beams and ``scan_time`` the time between scans,
    both used by de-skewing.
    """

    header: Header
    angle_min: float
    angle_max: float
    angle_increment: float
    time_increment: float
    scan_time: float
    range_min: float
    range_max: float
    ranges: Float32Array
    intensities: Float32Array = field(default_factory=lambda: np.zeros(0, dtype=np.float32))

    def __post_init__(self) -> None:
        self.ranges = np.asarray(self.ranges, dtype=np.float32)
        self.intensities = np.asarray(self.intensities, dtype=np.float32)

    @property
    def angles(self) -> FloatArray:
        return np.asarray(self.angle_min + np.arange(self.ranges.size) * self.angle_increment, dtype=np.float64)

    @property
    def valid_mask(self) -> npt.NDArray[np.bool_]:
        r = self.ranges
        return np.isfinite(r) & (r >= self.range_min) & (r <= self.range_max)

    def points(self) -> FloatArray:
        """Valid returns as an (N, 2) array of x, y in the scan's frame."""
        mask = self.valid_mask
        a = self.angles[mask]
        r = self.ranges[mask].astype(np.float64)
        return np.column_stack((r * np.cos(a), r * np.sin(a)))


#: appended to a pseudo-laser's frame id for its registration scan (sharper ranges for SLAM, not for obstacles)
REGISTRATION_SUFFIX = "_registration"


class ScanSource(Enum):
    """Where a slot of a fused scan came from."""

    NONE = 0
    LIDAR = 1
    DEPTH = 2


@dataclass(slots=True)
class FusedScan:
    """A scan after LIDAR/depth fusion (paper eq. 9), with the provenance of every slot."""

    scan: LaserScan
    source: npt.NDArray[np.uint8]  # ScanSource values per slot
    #: the same LIDAR slots fused with the depth camera's registration scan (ray-sampled, gated: sharper
    #: than the obstacle scan's nearest pixel), where the pseudo-laser makes one; SLAM registers this
    registration: FusedScan | None = None

    def count(self, source: ScanSource) -> int:
        return int(np.count_nonzero(self.source == source.value))

    def for_registration(self) -> FusedScan:
        """The scan SLAM should register: the registration fusion where there is one, else this scan."""
        return self.registration if self.registration is not None else self


@dataclass(slots=True, frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics as in sensor_msgs/CameraInfo (K matrix entries), image size in pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @staticmethod
    def from_fov(width: int, height: int, hfov_deg: float, vfov_deg: float) -> CameraIntrinsics:
        fx = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
        fy = (height / 2) / math.tan(math.radians(vfov_deg) / 2)
        return CameraIntrinsics(width, height, fx, fy, (width - 1) / 2, (height - 1) / 2)


@dataclass(slots=True)
class DepthImage:
    """A depth image in metres (float32, rows x cols; 0 or nan = no return), optical frame.

    The optical frame is z forward, x right, y down (REP-103 ``_optical`` suffix convention).
    """

    header: Header
    depth: Float32Array
    intrinsics: CameraIntrinsics
    range_min: float = 0.6
    range_max: float = 8.0

    def __post_init__(self) -> None:
        self.depth = np.asarray(self.depth, dtype=np.float32)
        if self.depth.shape != (self.intrinsics.height, self.intrinsics.width):
            raise ValueError(
                f"depth image shape {self.depth.shape} does not match intrinsics "
                f"{self.intrinsics.height} x {self.intrinsics.width}"
            )


@dataclass(slots=True)
class Image:
    """A colour or thermal image. ``encoding`` as in sensor_msgs/Image (``rgb8``, ``mono16``, ``32FC1``)."""

    header: Header
    data: npt.NDArray[np.generic]
    encoding: str


@dataclass(slots=True, frozen=True)
class ImuSample:
    """One IMU reading in the IMU frame: angular velocity (rad/s) and linear acceleration (m/s^2).

    A resting, level IMU reads ``linear_acceleration = (0, 0, +9.81)`` (the specific force), as
    sensor_msgs/Imu does. ``orientation`` is set only by devices or filters that estimate it.
    """

    header: Header
    angular_velocity: tuple[float, float, float]
    linear_acceleration: tuple[float, float, float]
    orientation: Attitude | None = None
    temperature_c: float | None = None


@dataclass(slots=True, frozen=True)
class AttitudeEstimate:
    """Roll / pitch / yaw-rate from an attitude filter, with the gyro bias it has estimated."""

    header: Header
    attitude: Attitude
    yaw_rate: float
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(slots=True, frozen=True)
class WheelOdometry:
    """Odometry integrated from the track encoders, in the ``odom`` frame.

    ``pose`` drifts; ``linear`` (m/s, forward) and ``angular`` (rad/s) are body-frame velocities.
    ``left_ticks`` / ``right_ticks`` are the raw cumulative encoder counts where a device has them.
    """

    header: Header
    pose: Pose2D
    linear: float
    angular: float
    left_ticks: int | None = None
    right_ticks: int | None = None


@dataclass(slots=True, frozen=True)
class PoseStamped:
    """A pose estimate in ``header.frame_id`` (``map`` for SLAM, ``world`` for ground truth)."""

    header: Header
    pose: Pose2D
    attitude: Attitude | None = None
    z: float = 0.0


# --------------------------------------------------------------------------- run status


@dataclass(slots=True, frozen=True)
class SensorWait:
    """The runtime's stale-input guard entered (``waiting``) or left the "waiting for sensors" state.

    ``inputs`` names the stale control inputs (``scan``, ``pose``, ``imu``...) with the device or
    stage they come from (``scan (lidar)``), ``ages_s`` their ages at ``header.stamp`` (run clock; the
    age of an input that has not come back yet when leaving is the wait). Published on the observer bus.
    """

    header: Header
    waiting: bool
    inputs: tuple[str, ...] = ()
    ages_s: tuple[float, ...] = ()
    reason: str = ""


# --------------------------------------------------------------------------- commands


@dataclass(slots=True, frozen=True)
class VelocityCommand:
    """Body velocity command (geometry_msgs/Twist reduced to the plane): m/s forward, rad/s CCW."""

    stamp: float
    linear: float
    angular: float


@dataclass(slots=True, frozen=True)
class TrackCommand:
    """Left and right track speeds (m/s at the track surface), what the chassis executes."""

    stamp: float
    left: float
    right: float

    @staticmethod
    def from_velocity(cmd: VelocityCommand, track_width: float) -> TrackCommand:
        half = cmd.angular * track_width / 2.0
        return TrackCommand(cmd.stamp, cmd.linear - half, cmd.linear + half)

    def to_velocity(self, track_width: float) -> VelocityCommand:
        return VelocityCommand(self.stamp, (self.left + self.right) / 2.0, (self.right - self.left) / track_width)

    @staticmethod
    def stop(stamp: float) -> TrackCommand:
        return TrackCommand(stamp, 0.0, 0.0)


# --------------------------------------------------------------------------- maps and paths


@dataclass(slots=True)
class OccupancyGrid:
    """A 2D occupancy grid in ROS map_server / nav_msgs terms.

    ``data`` is int8 (rows = y, cols = x): -1 unknown, 0 free .. 100 occupied. Cell (row, col)
    covers ``origin + (col, row) * resolution`` to one resolution further: row 0 is the *lowest* y
    (nav_msgs convention; map_server's PGM is written top row = highest y). ``origin`` is the pose of
    cell (0, 0)'s corner in ``frame_id``; its yaw is normally 0.
    """

    resolution: float
    origin: Pose2D
    data: Int8Array
    frame_id: str = "map"
    stamp: float = 0.0

    def __post_init__(self) -> None:
        self.data = np.asarray(self.data, dtype=np.int8)
        if self.data.ndim != 2:
            raise ValueError(f"occupancy grid must be 2-D, got shape {self.data.shape}")
        if not self.resolution > 0:
            raise ValueError(f"occupancy grid resolution must be positive, got {self.resolution}")

    @property
    def height(self) -> int:
        return int(self.data.shape[0])

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of the cell containing world point (x, y); may lie outside the grid."""
        col = math.floor((x - self.origin.x) / self.resolution)
        row = math.floor((y - self.origin.y) / self.resolution)
        return row, col

    def cell_to_world(self, row: int, col: int) -> tuple[float, float]:
        """World coordinates of the centre of cell (row, col)."""
        return (
            self.origin.x + (col + 0.5) * self.resolution,
            self.origin.y + (row + 0.5) * self.resolution,
        )

    def cell_centres(self, rows: npt.NDArray[np.integer], cols: npt.NDArray[np.integer]) -> FloatArray:
        """World coordinates of the centres of cells (rows[k], cols[k]): :meth:`cell_to_world` for arrays, (N, 2)."""
        return np.column_stack((self.origin.x + (cols + 0.5) * self.resolution,
                                self.origin.y + (rows + 0.5) * self.resolution))

    def in_bounds(self, row: int, col: int) -> bool:
        return 0 <= row < self.height and 0 <= col < self.width

    def occupied_mask(self, threshold: int = 65, unknown_is_occupied: bool = False) -> npt.NDArray[np.bool_]:
        mask = self.data >= threshold
        if unknown_is_occupied:
            mask |= self.data < 0
        return mask


@dataclass(slots=True)
class Path:
    """An ordered list of poses (nav_msgs/Path), as an (N, 2) array of x, y plus optional yaws."""

    header: Header
    points: FloatArray
    yaws: FloatArray | None = None

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=np.float64).reshape(-1, 2)

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def length(self) -> float:
        if len(self) < 2:
            return 0.0
        return float(np.sum(np.linalg.norm(np.diff(self.points, axis=0), axis=1)))


# --------------------------------------------------------------------------- environment


class GasSpecies(Enum):
    CH4 = "CH4"
    CO = "CO"
    H2S = "H2S"
    O2 = "O2"


GAS_UNITS: dict[GasSpecies, str] = {
    GasSpecies.CH4: "%LEL",
    GasSpecies.CO: "ppm",
    GasSpecies.H2S: "ppm",
    GasSpecies.O2: "%vol",
}


@dataclass(slots=True, frozen=True)
class GasReading:
    """One gas concentration. Units: CH4 in %LEL, CO and H2S in ppm, O2 in %vol (``GAS_UNITS``)."""

    header: Header
    species: GasSpecies
    value: float
    unit: str


@dataclass(slots=True, frozen=True)
class TemperatureReading:
    header: Header
    celsius: float


@dataclass(slots=True, frozen=True)
class HumidityReading:
    header: Header
    relative_percent: float


@dataclass(slots=True, frozen=True)
class WaterLevelReading:
    """Standing water depth under the robot (m above the floor)."""

    header: Header
    depth_m: float


# --------------------------------------------------------------------------- obstacles


@dataclass(slots=True, frozen=True)
class Obstacle:
    """A detected obstacle: centre, radius (m) and velocity estimate in ``frame_id``."""

    x: float
    y: float
    radius: float
    vx: float = 0.0
    vy: float = 0.0
    dynamic: bool = False


@dataclass(slots=True)
class ObstacleList:
    header: Header
    obstacles: list[Obstacle] = field(default_factory=list)


Message = (
    LaserScan
    | FusedScan
    | DepthImage
    | Image
    | ImuSample
    | AttitudeEstimate
    | WheelOdometry
    | PoseStamped
    | VelocityCommand
    | TrackCommand
    | OccupancyGrid
    | Path
    | GasReading
    | TemperatureReading
    | HumidityReading
    | WaterLevelReading
    | ObstacleList
    | SensorWait
)


def is_ground_truth(message: Message) -> bool:
    header = getattr(message, "header", None)
    return header is not None and header.frame_id == GROUND_TRUTH_FRAME


def stamp_of(message: Message) -> float:
    """The time stamp of any message."""
    header = getattr(message, "header", None)
    if header is not None:
        return float(header.stamp)
    if isinstance(message, FusedScan):
        return message.scan.header.stamp
    return float(getattr(message, "stamp", 0.0))
