"""The keyframe graph SLAM engine behind the ``adaptive`` and ``fixed-keyframe`` plugins.

Per scan (paper section 3.3, Figure 7; ../shared/docs/paper-notes.md):

1. **Prediction** P_I: the last pose moved by the wheel-odometry increment since the last scan
   (constant velocity when there is no odometry), its heading increment replaced by the IMU's
   when an IMU is present.
2. **Tilt test** (adaptive policy, only with an IMU): AAE = angle between the keyframe's and the
   current IMU attitude (roll and pitch; ``aae_mode="full"`` includes yaw). AAE >= theta -> the scan
   is a registration failure: it is not registered or mapped, its pose is the prediction.
3. **Registration** P_L: point-to-line ICP of the scan against a local submap (the last
   ``submap_keyframes`` keyframes), with the prediction as a Gaussian prior. A match with too few
   inliers also counts as a failure.
4. **K consecutive failures** -> the engine is *degraded*: it carries the pose on IMU + wheel
   odometry, counts the spell, and re-anchors on the next scan that passes both tests, the tilt
   test then against gravity, or (``reanchor="steady"``) on one whose attitude has stopped
   changing (the robot settled on a long ramp).
5. **Keyframe**: ATE_trans = |translation of P0^-1 P_L| > tau (adaptive), or every ``tau`` metres
   of odometry (fixed policy, no tilt test). A rotation larger than ``keyframe_yaw_deg`` also
   makes a keyframe (rotation in place shows new structure).
6. **Back end**: a keyframe pose graph with a registration factor, a wheel-odometry factor and
   an IMU pre-integration (heading) factor between adjacent keyframes, and loop-closure factors
   (correlative search + ICP against the submap around an older keyframe, Cauchy kernel).
   After optimisation the submap and the map are rebuilt from the optimised keyframes, and every
   scan's pose is its keyframe's optimised pose composed with its registered offset.

With an IMU, along the trench's weak axis: the odometry is projected onto the map plane with the
pitch and scaled by an online slip estimate, and registration corrections are limited per scan
(a scan plane meeting a ramp moves with the robot's pitch and pulls the pose back).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from pydantic import Field
from trenchbot.core.messages import AttitudeEstimate, ImuSample, LaserScan, Pose2D, ScanSource, WheelOdometry
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.slam.geometry import between, compose, rot, transform_points, wrap
from trenchbot.plugins.slam.grid_map import LogOddsGrid
from trenchbot.plugins.slam.imu import ImuTracker, rotation_angle, tilt_angle
from trenchbot.plugins.slam.pose_graph import Factor, PoseGraph
from trenchbot.plugins.slam.scan_matching import (
    LikelihoodField,
    PointSubmap,
    correlative_search,
    icp_point_to_line,
    scan_normals,
    scan_points,
    voxel_filter,
)


def _either(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
    """The union of two beam masks, either of which may be None (no beams)."""
    if a is None:
        return b
    return a if b is None else a | b


def _without_beams(scan: LaserScan, beams: np.ndarray) -> LaserScan:
    ranges = scan.ranges.copy()
    ranges[beams] = np.nan
    return LaserScan(scan.header, scan.angle_min, scan.angle_max, scan.angle_increment, scan.time_increment,
                     scan.scan_time, scan.range_min, scan.range_max, ranges, scan.intensities)


def _clamp_along_weak_axis(result: Any, predicted: np.ndarray, ratio: float, limit: float) -> tuple[Any, bool]:
    """Where a registration's xy information is degenerate (min/max eigenvalue below ``ratio``), clamp
    its correction of ``predicted`` along the weak eigenvector to ``limit`` (0: keep the prediction
    there) and drop the information along it (P I P stays positive semi-definite). Returns the
    result, and whether it was clamped."""
    info = result.information
    eigval, eigvec = np.linalg.eigh(info[:2, :2])
    if eigval[1] <= 0 or eigval[0] >= ratio * eigval[1]:
        return result, False
    e = eigvec[:, 0]
    along = float(e @ (result.pose[:2] - predicted[:2]))
    if limit > 0 and abs(along) <= limit:
        return result, False
    pose = result.pose.copy()
    pose[:2] -= e * (along - math.copysign(limit, along))
    keep = np.eye(3)
    keep[:2, :2] -= np.outer(e, e)
    return replace(result, pose=pose, information=keep @ info @ keep), True


def _yaw_only(attitude: np.ndarray) -> np.ndarray:
    """The level attitude with the same heading (reference for an absolute tilt test)."""
    yaw = math.atan2(attitude[1, 0], attitude[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class EngineConfig(PluginConfig):
    """Parameters of the engine; the SLAM plugins expose them as their Config."""

    # keyframe policy (paper eqs. 10-11)
    policy: Literal["adaptive", "fixed"] = Field("adaptive", description="adaptive (paper) or fixed spacing")
    theta_deg: float | None = Field(5.0, gt=0, description="AAE threshold (deg); null = tilt test off")
    tau_m: float = Field(0.2, gt=0, description="ATE_trans threshold / fixed keyframe spacing (m)")
    k_failures: int = Field(10, ge=1, description="consecutive failures before the degraded state")
    silent_scans_k: int = Field(
        5, ge=1, description="degraded also while no scan has come for this many scan periods (the time from the "
        "IMU / odometry stamps and the run clock)")
    aae_reference: Literal["keyframe", "level"] = Field(
        "keyframe", description="tilt relative to the keyframe's attitude (paper) or to level (gravity)")
    reanchor: Literal["level", "steady"] = Field(
        "steady", description="a degraded engine re-anchors on the next level scan, or also on one whose attitude has "
        "been steady (steady_deg over steady_scans: the robot settled on a slope)")
    steady_scans: int = Field(5, ge=1, description="scans over which the attitude must be steady (reanchor: steady)")
    steady_deg: float = Field(0.5, gt=0, description="largest tilt change over steady_scans that counts as steady (deg)")
    restart_travel_m: float = Field(
        1.0, ge=0, description="a degraded engine whose level scans do not match starts a new keyframe at the "
        "prediction once it has driven this far without a registration (m)")
    aae_mode: Literal["tilt", "full"] = Field("tilt", description="AAE from roll+pitch only, or the full 3D rotation")
    keyframe_yaw_deg: float = Field(15.0, gt=0, description="a rotation this large also makes a keyframe")
    floor_filter: bool = Field(True, description="drop returns where the IMU-tilted scan plane meets the floor")
    lidar_height: float | None = Field(
        None, gt=0, description="lidar height above the floor (m) for floor_filter; null = the lidar mount's z")
    floor_margin: float = Field(0.8, gt=0, le=1.0)
    use_imu: bool = Field(True, description="use IMU heading for prediction and IMU factors")
    use_odometry: bool = Field(True, description="use wheel odometry for prediction and odometry factors")
    project_odometry: bool = Field(True, description="project the odometry onto the map plane with the IMU pitch")
    odometry_scale: bool = Field(
        True, description="with an IMU, estimate the odometry's scale (track slip) from registrations that pin the "
        "position along the motion, and apply it to the odometry")
    scale_anchor_info: float = Field(
        2.0e4, gt=0, description="a registered scan whose information along the motion (1/m^2) is at least this "
        "(and whose correction was not limited) anchors a scale sample")
    scale_baseline_m: float = Field(1.0, gt=0, description="odometry travel between the two anchors of a sample (m)")
    normals_per_source: bool = Field(
        True, description="fit a keyframe's normals within each scan source (LIDAR, depth), not across them")
    scale_samples: int = Field(15, ge=1, description="the scale is the median of the last this many samples")
    scale_min_samples: int = Field(3, ge=1, description="samples before the scale is applied")
    scale_estimator: Literal["anchored-runs", "samples"] = Field(
        "samples", description="anchored-runs: registered over odometry displacement across runs of anchoring "
        "scans, each measured against the submap its run started on; samples: the median of scale_baseline_m "
        "samples between consecutive anchors (session 8)")
    scale_run_step_m: float = Field(
        0.25, gt=0, description="anchored-runs: odometry travel between measurements of a run against its submap (m)")
    scale_run_gap_s: float = Field(
        0.35, gt=0, description="anchored-runs: a run ends when no scan anchored it for this long (s)")
    scale_min_travel_m: float = Field(
        1.0, gt=0, description="anchored-runs: anchored odometry travel before the scale is applied (m)")
    scale_window_m: float = Field(
        10.0, gt=0, description="anchored-runs: the scale is taken over the most recent runs, this much travel (m)")
    scale_limits: tuple[float, float] = Field((0.85, 1.15), description="the scale is clipped to this range")
    # front end
    min_range: float = Field(0.1, ge=0)
    max_range: float = Field(30.0, gt=0, description="beams beyond this are not registered")
    scan_voxel: float = Field(0.0, ge=0, description="voxel filter of the scan before ICP (0 = off)")
    degeneracy_ratio: float = Field(
        0.05, ge=0, lt=1, description="ICP xy information min/max eigenvalue ratio below which the prediction "
        "is kept along the weak axis (0 = off)")
    axial_ratio: float = Field(
        0.5, ge=0, le=1, description="with an IMU, below this xy information min/max eigenvalue ratio, corrections "
        "along the weak axis are limited to axial_step_m + axial_step_frac x the predicted step per scan (0 = off)")
    axial_step_m: float = Field(0.003, ge=0, description="weak-axis correction allowed per scan (m)")
    axial_step_frac: float = Field(0.05, ge=0, description="weak-axis correction allowed per metre of predicted motion")
    dynamic_free_logodds: float | None = Field(
        -2.0, description="returns in map cells whose neighbourhood (dynamic_radius_m) the keyframes saw free "
        "at least this strongly (log-odds) are moving things: not registered, not mapped (null = off)")
    dynamic_radius_m: float = Field(0.15, ge=0, description="neighbourhood that must be free for a dynamic return")
    dynamic_resolution: float = Field(0.1, gt=0, description="cell size of the free-space grid (m)")
    registration_sources: Literal["all", "lidar"] = Field(
        "all", description="which returns of a fused scan are registered (and make the keyframes' submap points): "
        "'all', or 'lidar': the depth camera's go into the occupancy map only (without them the wheels' 2 % "
        "slip goes uncorrected along the featureless middle of a straight trench; their along-track pull came "
        "from normals fitted across sources, see normals_per_source: docs/slam.md)")
    new_source_beams: int = Field(
        10, ge=1, description="a source (LIDAR, depth) with at least this many returns that the keyframe has "
        "none of is left out of the registration, and the scan, if it registers, becomes a keyframe")
    submap_keyframes: int = Field(20, ge=1)
    submap_voxel: float = Field(0.05, gt=0)
    icp_iterations: int = Field(25, ge=1)
    icp_max_distance: float = Field(0.6, gt=0, description="initial correspondence gate (m)")
    icp_min_distance: float = Field(0.15, gt=0, description="final correspondence gate (m)")
    icp_huber: float = Field(0.04, gt=0)
    icp_sigma: float = Field(0.05, gt=0, description="point-to-line noise used for the information (m)")
    min_inlier_fraction: float = Field(0.35, ge=0, le=1)
    second_hypothesis_below: float = Field(
        0.9, ge=0, le=1, description="inlier fraction below which a constant-velocity start is also tried")
    recover_below: float = Field(0.8, ge=0, le=1, description="inlier fraction that triggers a correlative search")
    recover_window_xy: float = Field(0.5, gt=0)
    recover_window_yaw_deg: float = Field(15.0, gt=0)
    max_correction_m: float = Field(1.0, gt=0, description="larger ICP corrections of the prediction = failure")
    correction_growth_per_m: float = Field(
        0.05, ge=0, description="allowed extra correction per metre travelled since the last registered scan")
    # motion model (1 sigma)
    odom_sigma_xy: float = Field(0.05, gt=0, description="m")
    odom_sigma_xy_per_m: float = Field(0.1, ge=0)
    odom_sigma_yaw: float = Field(0.05, gt=0, description="rad")
    odom_sigma_yaw_per_rad: float = Field(0.1, ge=0)
    odom_reject_sigmas: float = Field(4.0, gt=0, description="odometry factors this far from a good registration are dropped")
    registration_floor_xy: float = Field(0.01, gt=0, description="registration factor sigma floor (m)")
    registration_floor_yaw: float = Field(math.radians(0.3), gt=0)
    registration_info_scale: float = Field(1.0, gt=0, description="ICP information is scaled by this")
    # loop closure
    loop_closure: bool = True
    loop_every: int = Field(2, ge=1, description="try a loop closure every n-th keyframe")
    loop_min_gap_m: float = Field(10.0, ge=0, description="travel between a keyframe and its loop candidates")
    loop_search_radius: float = Field(4.0, gt=0)
    loop_window_xy: float = Field(1.0, gt=0)
    loop_window_yaw_deg: float = Field(12.0, gt=0)
    loop_min_score: float = Field(0.55, ge=0, le=1)
    loop_min_inliers: float = Field(0.6, ge=0, le=1)
    loop_submap_half: int = Field(6, ge=1, description="keyframes either side of the candidate")
    loop_min_conditioning: float = Field(0.2, ge=0, le=1, description="min/max eigenvalue of the match's xy information")
    loop_max_correction_m: float = Field(0.2, gt=0, description="loop corrections beyond this + drift are rejected")
    loop_drift_per_m: float = Field(0.01, ge=0, description="allowed drift per metre travelled since the candidate")
    loop_max_correction_deg: float = Field(2.0, gt=0)
    loop_drift_deg_per_m: float = Field(0.02, ge=0)
    loop_sigma_xy: float = Field(0.05, gt=0)
    loop_sigma_yaw: float = Field(math.radians(1.0), gt=0)
    loop_kernel_scale: float = Field(1.0, gt=0, description="Cauchy scale in sigmas")
    optimize_every: int = Field(10, ge=1, description="keyframes between optimisations once a loop is pending")
    backend: Literal["auto", "scipy", "gtsam"] = "scipy"
    # map
    map_resolution: float = Field(0.05, gt=0)
    map_max_range: float = Field(20.0, gt=0)


@dataclass(slots=True)
class Keyframe:
    index: int
    scan_index: int
    stamp: float
    points: np.ndarray  # scan frame, voxelised
    normals: np.ndarray  # scan frame
    scan: LaserScan
    odom: np.ndarray | None
    attitude: np.ndarray | None
    travelled: float  # odometry / estimate path length at this keyframe
    dynamic: np.ndarray | None = None  # beams that hit moving things (mapped as free space, no hit)
    sources: frozenset[int] = frozenset()  # scan sources (ScanSource values) with returns in this keyframe


@dataclass(slots=True)
class _ScaleRun:
    """A run of scans that anchor the position along the motion (see ``_measure_anchored_run``)."""

    submap: PointSubmap  # what the run's first scan was registered against
    pose0: np.ndarray
    odom0: np.ndarray  # unscaled odometry at the first scan
    last_t: float
    registered: float = 0.0  # displacement from pose0 at the last measurement, against ``submap``
    odometry: float = 0.0  # the unscaled odometry's over the same span


@dataclass(slots=True)
class ScanRecord:
    stamp: float
    keyframe: int  # -1 before the first keyframe
    offset: np.ndarray  # pose relative to the keyframe (front-end estimate)
    status: str  # keyframe | registered | tilted | failed | first
    inliers: float = float("nan")  # ICP inlier fraction (nan when not registered)


@dataclass
class EngineStats:
    scans: int = 0
    keyframes: int = 0
    registered: int = 0
    tilt_failures: int = 0
    registration_failures: int = 0
    degraded_spells: int = 0
    degraded_scans: int = 0
    recoveries: int = 0
    floor_points: int = 0
    second_hypotheses: int = 0
    degenerate_scans: int = 0
    dynamic_returns: int = 0
    source_keyframes: int = 0
    axial_limited: int = 0
    submap_restarts: int = 0
    loops_degenerate: int = 0
    loops_inconsistent: int = 0
    loop_attempts: int = 0
    loop_closures: int = 0
    loops_rejected_by_kernel: int = 0
    optimizations: int = 0
    imu_factors: int = 0
    odometry_factors: int = 0
    odometry_rejected: int = 0
    scan_times_ms: list[float] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


class GraphSlamEngine:
    """See the module docstring. Feed ``add_imu`` / ``add_odometry`` / ``add_scan`` in stamp order."""

    def __init__(self, config: EngineConfig, *, lidar_offset: np.ndarray | None = None,
                 lidar_height: float = 0.16) -> None:
        self.config = config
        self.lidar_height = config.lidar_height if config.lidar_height is not None else lidar_height
        self.lidar_offset = np.zeros(3) if lidar_offset is None else np.asarray(lidar_offset, float)
        self.graph = PoseGraph()
        self.keyframes: list[Keyframe] = []
        self._map_cache: tuple[int, int, LogOddsGrid] | None = None  # (optimisations, keyframes, grid) of build_map
        self.scans: list[ScanRecord] = []
        self.stats = EngineStats()
        self.imu = ImuTracker()
        self._odom_t: list[float] = []
        self._odom_p: list[np.ndarray] = []
        self._odom_raw: np.ndarray | None = None
        self._odom_u: list[np.ndarray] = []  # the same odometry, projected but not scaled (scale samples)
        self._odom_scale = 1.0
        self._scale_samples: list[float] = []
        self._scale_anchor: tuple[np.ndarray, np.ndarray] | None = None  # (pose, unscaled odometry)
        self._scale_run: _ScaleRun | None = None
        self._scale_runs: list[tuple[float, float]] = []  # (registered, odometry) displacement of ended runs
        self._last_pose: np.ndarray | None = None
        self._last_stamp: float | None = None
        self._last_odom: np.ndarray | None = None
        self._velocity = np.zeros(3)  # per second, body frame (no-odometry prediction)
        self._submap: PointSubmap | None = None
        self._free_space: LogOddsGrid | None = None  # keyframes' rays, for telling moving returns apart
        self._submap_field: LikelihoodField | None = None
        self._failures = 0
        self._degraded = False
        self._travelled = 0.0
        self._unregistered_travel = 0.0
        self._loop_fields: dict[int, tuple[LikelihoodField, PointSubmap]] = {}
        self._pending_loops = 0
        self._since_opt = 0
        self._tilt_warned = False
        self.loop_log: list[tuple[Any, ...]] = []
        self.debug: list[dict[str, Any]] | None = None
        self._recovered = False
        self._recent_attitudes: list[np.ndarray] = []
        self._steady_reanchor = False
        self._last_aae = float("nan")

    # ------------------------------------------------------------------ inputs

    def add_imu(self, sample: ImuSample) -> None:
        if self.config.use_imu:
            self.imu.add(sample)

    def add_attitude(self, estimate: AttitudeEstimate) -> None:
        if self.config.use_imu:
            self.imu.add_attitude(estimate)

    def add_odometry(self, odom: WheelOdometry) -> None:
        if not self.config.use_odometry:
            return
        t = float(odom.header.stamp)
        raw = np.array([odom.pose.x, odom.pose.y, odom.pose.yaw])
        if not np.all(np.isfinite(raw)) or (self._odom_t and t < self._odom_t[-1]):
            return
        p, u = self._horizontal_odometry(raw)
        if self._odom_t and t == self._odom_t[-1]:
            self._odom_p[-1], self._odom_u[-1] = p, u
            return
        self._odom_t.append(t)
        self._odom_p.append(p)
        self._odom_u.append(u)
        if len(self._odom_t) > 20000:
            del self._odom_t[:10000], self._odom_p[:10000], self._odom_u[:10000]

    def _horizontal_odometry(self, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The wheel odometry projected onto the map plane with the IMU's pitch, then scaled by the
        slip estimate (see :meth:`_sample_odometry_scale`); and the same without the scale.

        The tracks measure the distance along the floor; on a ramp of pitch p the map plane sees
        cos(p) of it (1 % at 8 deg, 2.2 % at 12 deg: what the odometry alone overstates a trench
        with slopes by). Without an IMU the odometry is not projected (nor scaled: the scale is
        only learnt with an IMU).
        """
        last, self._odom_raw = self._odom_raw, raw
        if last is None or not self._odom_p:
            return raw, raw
        d = between(last, raw)
        if self.imu_active and self.config.project_odometry:
            r = self.imu.attitude()
            d[:2] *= math.hypot(r[0, 0], r[1, 0])  # horizontal share of the body's forward axis
        unscaled = compose(self._odom_u[-1], d)
        d[:2] *= self._odom_scale
        return compose(self._odom_p[-1], d), unscaled

    def odometry_at(self, t: float, *, unscaled: bool = False) -> np.ndarray | None:
        """Odometry pose interpolated at ``t`` (held at the ends within 0.2 s), or None."""
        ts = self._odom_t
        track = self._odom_u if unscaled else self._odom_p
        if not ts or t < ts[0] - 0.2 or t > ts[-1] + 0.2:
            return None
        k = int(np.searchsorted(ts, t))
        if k <= 0:
            return track[0].copy()
        if k >= len(ts):
            return track[-1].copy()
        t0, t1 = ts[k - 1], ts[k]
        a = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        p0, p1 = track[k - 1], track[k]
        d = between(p0, p1)
        return compose(p0, d * a)

    @property
    def degraded(self) -> bool:
        return self._degraded

    @property
    def imu_active(self) -> bool:
        return self.config.use_imu and self.imu.active

    # ------------------------------------------------------------------ per scan

    def add_scan(self, scan: LaserScan, sources: np.ndarray | None = None) -> np.ndarray:
        """Process one scan; returns its (front-end) robot pose in the map frame.

        ``sources``: per beam, where its return came from (``ScanSource`` values of a fused scan);
        a source that starts returning (the depth camera's first frames) is registered only once a
        keyframe holds it (see :meth:`_unmatched_source_beams`).
        """
        start = time.perf_counter()
        cfg = self.config
        t = float(scan.header.stamp)
        if cfg.floor_filter and self.imu_active:
            scan = self._drop_floor_hits(scan)
        unregistered = self._unregistered_source_beams(sources)
        if unregistered is not None:  # as if those beams had no return, for the new-source test too
            sources = np.where(unregistered, ScanSource.NONE.value, sources)
        present = self._sources_present(scan, sources)
        odom = self.odometry_at(t)
        if self._last_pose is None:
            pose = np.zeros(3)
            self._new_keyframe(scan, self._points(scan, unregistered), t, pose, odom, None, first=True,
                               sources=present, beams=(sources, unregistered))
            self._finish_scan(t, pose, odom, start)
            return pose
        predicted, prior_info, delta = self._predict(t, odom)
        dynamic = self._dynamic_returns(scan, predicted)
        excluded = _either(dynamic, unregistered)  # neither registered nor kept as keyframe points
        full = self._points(scan, excluded)
        unmatched = self._unmatched_source_beams(sources, present)
        pts = full
        if unmatched is not None:
            pts = self._points(scan, _either(unmatched, excluded))
        attitude = self.imu.attitude() if self.imu_active else None
        status = "registered"
        pose = predicted
        self._recovered = False
        result = None
        tilted = self._tilt_failed(attitude)
        if tilted:
            status = "tilted"
            self.stats.tilt_failures += 1
        elif pts.shape[0] < 10 or self._submap is None:
            status = "failed"
        else:
            result = self._icp(pts, self._submap, predicted, predicted, prior_info)
            # second hypothesis: constant velocity (odometry goes stale, then jumps, on real logs)
            alt = self._constant_velocity(t)
            if alt is not None and result.inlier_fraction < cfg.second_hypothesis_below and (
                    math.hypot(*(alt[:2] - predicted[:2])) > 0.05 or abs(wrap(alt[2] - predicted[2])) > math.radians(2.0)):
                weak = prior_info * 0.01
                second = self._icp(pts, self._submap, alt, alt, weak)
                self.stats.second_hypotheses += 1
                if second.inlier_fraction > result.inlier_fraction + 0.05:
                    result, predicted, prior_info = second, alt, weak
            if result.inlier_fraction < cfg.recover_below:
                result = self._recover(pts, predicted, prior_info, result)
            correction = math.hypot(*(result.pose[:2] - predicted[:2]))
            allowed = cfg.max_correction_m + cfg.correction_growth_per_m * self._unregistered_travel
            if result.inlier_fraction < cfg.min_inlier_fraction or correction > allowed:
                status = "failed"
            else:
                pose = result.pose
                if cfg.degeneracy_ratio > 0:
                    pose, result = self._keep_prediction_along_weak_axis(result, predicted)
                limited = False
                if cfg.axial_ratio > 0 and attitude is not None:
                    result, limited = self._limit_weak_axis_correction(result, predicted, math.hypot(delta[0], delta[1]))
                    pose = result.pose
                if cfg.odometry_scale and attitude is not None and odom is not None and not limited:
                    if cfg.scale_estimator == "samples":
                        self._sample_odometry_scale(t, pose, result.information)
                    else:
                        self._measure_anchored_run(t, pose, result.information, pts, prior_info)
        if status in ("tilted", "failed"):
            if status == "failed":
                self.stats.registration_failures += 1
            self._failures += 1
            if self._failures >= cfg.k_failures and not self._degraded:
                self._degraded = True
                # the scale anchor is kept across the spell: its next sample spans dead reckoning
                # plus the re-anchoring registration. Resetting it here was measured worse on the
                # rough bags (mean ATE 0.071 against 0.046 m over three seeds: fewer samples)
                self.stats.degraded_spells += 1
            if self._degraded:
                self.stats.degraded_scans += 1
        else:
            self.stats.registered += 1
            self._unregistered_travel = 0.0
            self._failures = 0
            self._degraded = False
        kf = self.keyframes[-1]
        kf_pose = self.graph.poses[kf.index]
        offset = between(kf_pose, pose)
        make_kf = False
        if status == "registered":
            if cfg.policy == "adaptive":
                make_kf = math.hypot(offset[0], offset[1]) > cfg.tau_m
            else:
                moved = self._odom_travel(kf, odom, offset)
                make_kf = moved >= cfg.tau_m
            make_kf = make_kf or abs(offset[2]) > math.radians(cfg.keyframe_yaw_deg)
            if unmatched is not None:
                make_kf = True
                self.stats.source_keyframes += 1
        restart = (status == "failed" and self._degraded and result is not None
                   and self._unregistered_travel >= cfg.restart_travel_m)
        if restart:
            # a level scan that does not match after the robot drove on through the spell (a long
            # ramp): a keyframe at the prediction, so that the next scans have something to match
            make_kf = True
            self.stats.submap_restarts += 1
            self._scale_anchor = None
            self._end_scale_run()
        if status == "registered" and self._steady_reanchor:
            make_kf = True  # the slope's attitude becomes the tilt test's reference
        self._travelled += math.hypot(delta[0], delta[1])
        if status != "registered":
            self._unregistered_travel += math.hypot(delta[0], delta[1])
        quality = result.inlier_fraction if result is not None else float("nan")
        if self.debug is not None:
            self.debug.append({"scan": len(self.scans), "pred": predicted, "pose": pose, "status": status,
                               "inliers": quality, "recovered": self._recovered, "aae": self._last_aae})
        if make_kf:
            self._new_keyframe(scan, full, t, pose, odom, None if restart else result, dynamic=dynamic,
                               sources=present, beams=(sources, excluded))
            self.scans.append(ScanRecord(t, self.keyframes[-1].index, np.zeros(3), "keyframe", quality))
        else:
            self.scans.append(ScanRecord(t, kf.index, offset, status, quality))
        self._finish_scan(t, pose, odom, start, append=False)
        return pose

    def _sources_present(self, scan: LaserScan, sources: np.ndarray | None) -> frozenset[int]:
        if sources is None:
            return frozenset()
        values, counts = np.unique(sources[scan.valid_mask], return_counts=True)
        return frozenset(int(v) for v, c in zip(values, counts, strict=True)
                         if c >= self.config.new_source_beams and v != ScanSource.NONE.value)

    def _unmatched_source_beams(self, sources: np.ndarray | None, present: frozenset[int]) -> np.ndarray | None:
        """Beams from a source the last keyframe has no returns from, or None.

        The depth camera's first frames arrive after the LIDAR's: its returns (cable trays, brackets,
        closer than the wall the LIDAR sees) have nothing to match in a LIDAR-only keyframe, and their
        constant pull under the Huber kernel rotates the registration by a degree or two. That error
        is then built into every later keyframe. Such a scan is registered without the new source
        and made a keyframe with all of it.
        """
        if sources is None:
            return None
        known = self.keyframes[-1].sources
        if not known:
            return None
        new = present - known
        if not new:
            return None
        return np.isin(sources, np.fromiter(new, dtype=sources.dtype))

    def _unregistered_source_beams(self, sources: np.ndarray | None) -> np.ndarray | None:
        """Beams whose source is not registered (``registration_sources``), or None when every beam is."""
        if sources is None or self.config.registration_sources == "all":
            return None
        mask = (sources != ScanSource.LIDAR.value) & (sources != ScanSource.NONE.value)
        return mask if mask.any() else None

    def _keyframe_geometry(self, scan: LaserScan, pts: np.ndarray, beam_sources: np.ndarray | None,
                           excluded: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """A keyframe's voxelised points and their normals.

        With ``normals_per_source`` each source's points get normals from their own neighbours: where
        the depth camera's field of view ends, the fused scan steps from the camera's nearer returns
        (trays, cables) to the LIDAR's wall. That step moves with the robot, and normals fitted across
        it would pull every later scan back towards the keyframe's position along the trench.
        """
        size = self.config.submap_voxel * 0.5
        kinds = [] if beam_sources is None else [v for v in np.unique(beam_sources) if v != ScanSource.NONE.value]
        if not self.config.normals_per_source or len(kinds) < 2:
            kf_pts = voxel_filter(pts, size)
            return kf_pts, scan_normals(kf_pts)
        assert beam_sources is not None
        parts = [voxel_filter(self._points(scan, _either(excluded, beam_sources != kind)), size) for kind in kinds]
        return np.vstack(parts), np.vstack([scan_normals(p) for p in parts])

    def _points(self, scan: LaserScan, without: np.ndarray | None = None) -> np.ndarray:
        """The scan's returns in the robot frame (minus the ``without`` beams), ready for registration."""
        cfg = self.config
        if without is not None:
            scan = _without_beams(scan, without)
        pts = scan_points(scan, min_range=cfg.min_range, max_range=cfg.max_range)
        if cfg.scan_voxel > 0:
            pts = voxel_filter(pts, cfg.scan_voxel)
        return transform_points(self.lidar_offset, pts) if np.any(self.lidar_offset) else pts

    def _dynamic_returns(self, scan: LaserScan, predicted: np.ndarray) -> np.ndarray | None:
        """Beams whose return lies where the keyframes' rays passed freely (a worker, a cart, a box
        that moved in): registering them drags the pose with the moving thing, mapping them leaves a
        ghost. A return is dynamic when every cell within ``dynamic_radius_m`` of it was seen free
        with log-odds <= ``dynamic_free_logodds``. None when there is none (or the test is off)."""
        grid = self._free_space
        if grid is None:
            return None
        cfg = self.config
        sensor = compose(predicted, self.lidar_offset)
        r = scan.ranges.astype(np.float64)
        valid = scan.valid_mask & (r >= cfg.min_range) & (r <= cfg.max_range)
        if not valid.any():
            return None
        a = scan.angles + sensor[2]
        rr = np.where(valid, r, 0.0)
        xy = np.column_stack((sensor[0] + rr * np.cos(a), sensor[1] + rr * np.sin(a)))
        rows, cols, inside = grid.cells(xy)
        dynamic = valid & inside
        w = round(cfg.dynamic_radius_m / grid.resolution)
        h, n = grid.logodds.shape
        for dr in range(-w, w + 1):
            for dc in range(-w, w + 1):
                rk, ck = rows + dr, cols + dc
                ok = (rk >= 0) & (rk < h) & (ck >= 0) & (ck < n)
                free = grid.logodds[np.clip(rk, 0, h - 1), np.clip(ck, 0, n - 1)] <= cfg.dynamic_free_logodds
                dynamic &= ok & free
        if not dynamic.any():
            return None
        self.stats.dynamic_returns += int(dynamic.sum())
        return dynamic

    def _update_free_space(self, keyframes: list[Keyframe]) -> None:
        cfg = self.config
        if cfg.dynamic_free_logodds is None:
            return
        if self._free_space is None:
            self._free_space = LogOddsGrid(cfg.dynamic_resolution, max_hit_range=cfg.map_max_range)
        for kf in keyframes:
            p = compose(self.graph.poses[kf.index], self.lidar_offset)
            self._free_space.insert_scan(Pose2D(float(p[0]), float(p[1]), float(p[2])), kf.scan, no_hit=kf.dynamic)

    def _icp(self, pts: np.ndarray, submap: PointSubmap, start: np.ndarray, predicted: np.ndarray,
             prior_info: np.ndarray | None) -> Any:
        cfg = self.config
        return icp_point_to_line(
            pts, submap, start,
            max_iterations=cfg.icp_iterations, max_distance=cfg.icp_max_distance,
            min_distance=cfg.icp_min_distance, huber=cfg.icp_huber, sigma=cfg.icp_sigma,
            prior=predicted if prior_info is not None else None, prior_information=prior_info,
        )

    def _keep_prediction_along_weak_axis(self, result: Any, predicted: np.ndarray) -> tuple[np.ndarray, Any]:
        """Degeneracy-aware update (Zhang, Kaess and Singh, ICRA 2016), translation only.

        Along a trench the scan pins the lateral position and the heading but hardly the position
        along the axis: the smallest eigenvalue of the ICP's xy information is a small fraction of
        the largest. What little the scan says along that direction comes mostly from viewpoint
        effects (where surfaces leave the field of view or the range), which pull the scan back onto
        its keyframe. Below ``degeneracy_ratio`` the correction along that eigenvector is dropped
        (the IMU + odometry prediction is kept there) and so is the registration factor's
        information along it, so that in the pose graph the odometry factor carries the axis.
        """
        result, clamped = _clamp_along_weak_axis(result, predicted, self.config.degeneracy_ratio, 0.0)
        self.stats.degenerate_scans += int(clamped)
        return result.pose, result

    def _sample_odometry_scale(self, t: float, pose: np.ndarray, information: np.ndarray) -> None:
        """Estimate the odometry's scale from scans that pin the position along the motion.

        Tracks slip: on a hard floor the ground moves ~2 % less than the tracks, on sand more. Where
        a registration constrains the position along the direction of motion (an end wall, an
        obstacle, a bracket in range) and was not limited, the scan anchors a sample: the
        registered displacement from the previous anchor over the unscaled odometry's, once that
        is ``scale_baseline_m`` long. The median of the last ``scale_samples`` then scales the
        odometry (prediction and pose-graph factors alike), which carries the pose where the trench
        shows nothing along its axis.
        """
        cfg = self.config
        if self._along_motion_information(pose, information) < cfg.scale_anchor_info:
            return
        odom = self.odometry_at(t, unscaled=True)
        if odom is None:
            return
        if self._scale_anchor is None:
            self._scale_anchor = (pose.copy(), odom)
            return
        pose0, odom0 = self._scale_anchor
        moved = float(np.hypot(*(odom[:2] - odom0[:2])))
        if moved < cfg.scale_baseline_m:
            return
        self._scale_anchor = (pose.copy(), odom)
        self._scale_samples.append(float(np.hypot(*(pose[:2] - pose0[:2]))) / moved)
        del self._scale_samples[:-cfg.scale_samples]
        if len(self._scale_samples) >= cfg.scale_min_samples:
            lo, hi = cfg.scale_limits
            self._odom_scale = float(np.clip(np.median(self._scale_samples), lo, hi))

    def _along_motion_information(self, pose: np.ndarray, information: np.ndarray) -> float:
        u = np.array([math.cos(pose[2]), math.sin(pose[2])])
        return float(u @ information[:2, :2] @ u)

    def _measure_anchored_run(self, t: float, pose: np.ndarray, information: np.ndarray, pts: np.ndarray,
                              prior_info: np.ndarray) -> None:
        """Estimate the odometry's scale over runs of scans that pin the position along the motion.

        A run starts at a registered scan whose information along the motion is at least
        ``scale_anchor_info`` (an end wall, an obstacle, a bracket in range) and keeps the submap it
        was registered against. Every ``scale_run_step_m`` of odometry the scan is registered
        against that same submap again: the displacement from the run's start is then measured
        against the same surfaces at both ends. The scan-to-submap pose cannot be used for this:
        keyframes are added as the robot drives, each with its registration error, and the submap
        the pose is pinned to drifts with them (a centimetre over a 2 m run, measured on Table 2:
        1 % of scale). A run ends when a scan no longer anchors it (or none did for
        ``scale_run_gap_s``): the robot left the surfaces' reach. The scale is the registered over
        the odometry displacement, summed over the most recent runs up to ``scale_window_m`` of
        travel (a length-weighted mean), applied once ``scale_min_travel_m`` of anchored travel is in.
        """
        cfg = self.config
        run = self._scale_run
        if run is not None and t - run.last_t > cfg.scale_run_gap_s:
            self._end_scale_run()
            run = None
        anchored = self._along_motion_information(pose, information) >= cfg.scale_anchor_info
        odom = self.odometry_at(t, unscaled=True)
        if not anchored or odom is None or self._submap is None:
            self._end_scale_run()
            return
        if run is None:
            self._scale_run = _ScaleRun(self._submap, pose.copy(), odom, t)
            return
        run.last_t = t
        moved = float(np.hypot(*(odom[:2] - run.odom0[:2])))
        if moved - run.odometry < cfg.scale_run_step_m:
            return
        result = self._icp(pts, run.submap, pose, pose, prior_info)
        if (result.inlier_fraction < cfg.min_inlier_fraction
                or self._along_motion_information(result.pose, result.information) < cfg.scale_anchor_info):
            self._end_scale_run()  # the run's surfaces are out of reach: its last measurement stands
            return
        run.registered = float(np.hypot(*(result.pose[:2] - run.pose0[:2])))
        run.odometry = moved
        self._update_scale()

    def _end_scale_run(self) -> None:
        run, self._scale_run = self._scale_run, None
        if run is not None and run.odometry > 0:
            self._scale_runs.append((run.registered, run.odometry))
            self._update_scale()

    def _update_scale(self) -> None:
        cfg = self.config
        runs = list(self._scale_runs)
        if self._scale_run is not None and self._scale_run.odometry > 0:
            runs.append((self._scale_run.registered, self._scale_run.odometry))
        registered = odometry = 0.0
        for reg, odo in reversed(runs):
            if odometry >= cfg.scale_window_m:
                break
            registered += reg
            odometry += odo
        if odometry >= cfg.scale_min_travel_m:
            lo, hi = cfg.scale_limits
            self._odom_scale = float(np.clip(registered / odometry, lo, hi))

    def _limit_weak_axis_correction(self, result: Any, predicted: np.ndarray, step: float) -> tuple[Any, bool]:
        """Along a trench's weak axis, trust the wheels over a sudden pull of the scan.

        What the scan says along the trench axis comes from a few surfaces across it: an end wall,
        an obstacle, or where the scan plane meets a ramp or a bump. The last kind moves with the
        robot's pitch, and registering it stops the pose while the robot drives on (the map
        shortens). A real surface corrects the odometry's drift, a few per cent of the distance
        driven, so per scan the correction along the weak axis is limited to ``axial_step_m`` +
        ``axial_step_frac`` x the predicted step; beyond that the pose keeps the limit and the
        registration factor loses its information along that axis. Only with an IMU: the limit
        trusts a prediction whose heading is the gyro's and whose step is projected onto the map
        plane; without one (the CARMEN logs) the engine cannot tell that the plane pitches either.
        Measured on the rough bag, limiting only while the attitude differs from the keyframe's
        was worse (ATE 0.16 m against 0.11 m): the plane also pitches against a level keyframe.
        Returns the result and whether it was limited.
        """
        limit = self.config.axial_step_m + self.config.axial_step_frac * step
        result, clamped = _clamp_along_weak_axis(result, predicted, self.config.axial_ratio, limit)
        self.stats.axial_limited += int(clamped)
        return result, clamped

    def _recover(self, pts: np.ndarray, predicted: np.ndarray, prior_info: np.ndarray, first: Any) -> Any:
        """A poor ICP match: search a window on the submap's likelihood field, refine, keep the better."""
        cfg = self.config
        self.stats.recoveries += 1
        assert self._submap is not None
        if self._submap_field is None:
            self._submap_field = LikelihoodField(self._submap.points, resolution=0.05, sigma=0.1)
        _, guess = correlative_search(
            self._submap_field, pts, predicted, window_xy=cfg.recover_window_xy,
            window_yaw=math.radians(cfg.recover_window_yaw_deg), step_xy=0.05, step_yaw=math.radians(1.0),
        )
        second = self._icp(pts, self._submap, guess, predicted, prior_info * 0.01)
        self._recovered = second.inlier_fraction > first.inlier_fraction
        return second if self._recovered else first

    def _drop_floor_hits(self, scan: LaserScan) -> LaserScan:
        """A copy of ``scan`` without the beams that a tilted scan plane sends into a level floor.

        With the IMU attitude R, a beam at bearing a has elevation e = (R d)_z; if e < 0 it meets a
        floor ``lidar_height`` below the lidar at h / -e. Returns at or beyond ``floor_margin`` of that
        distance are floor, not wall: they are what shortens the map on rough ground.
        """
        cfg = self.config
        r = self.imu.attitude()
        a = scan.angles + self.lidar_offset[2]
        ez = r[2, 0] * np.cos(a) + r[2, 1] * np.sin(a)
        with np.errstate(divide="ignore", invalid="ignore"):
            floor = np.where(ez < -1e-4, self.lidar_height / -ez, np.inf)
        hit = scan.ranges >= cfg.floor_margin * floor
        if not hit.any():
            return scan
        self.stats.floor_points += int(hit.sum())
        return _without_beams(scan, hit)

    def _odom_travel(self, kf: Keyframe, odom: np.ndarray | None, offset: np.ndarray) -> float:
        if odom is not None and kf.odom is not None:
            return float(np.hypot(*between(kf.odom, odom)[:2]))
        return float(np.hypot(offset[0], offset[1]))

    def _tilt_failed(self, attitude: np.ndarray | None) -> bool:
        cfg = self.config
        self._last_aae = float("nan")
        self._steady_reanchor = False
        if cfg.policy != "adaptive" or cfg.theta_deg is None:
            return False
        if attitude is None:
            if not self._tilt_warned:
                self._tilt_warned = True
                self.stats.notes.append("no IMU in the data: the tilt (AAE) test is skipped")
            return False
        self._recent_attitudes.append(attitude)
        del self._recent_attitudes[:-(cfg.steady_scans + 1)]
        ref = self.keyframes[-1].attitude
        if self._degraded and cfg.reanchor == "steady" and self._attitude_steady():
            self._steady_reanchor = True  # settled on a slope: the scan plane stays put again
            return False
        if cfg.aae_reference == "level" or self._degraded:
            # degraded: re-anchor on the next level scan; the keyframe's attitude may be the tilt
            # that started the spell, and on level ground every scan would fail against it
            ref = _yaw_only(attitude)
        if ref is None:
            return False
        aae = tilt_angle(ref, attitude) if cfg.aae_mode == "tilt" else rotation_angle(ref, attitude)
        self._last_aae = aae
        return aae >= math.radians(cfg.theta_deg)

    def _attitude_steady(self) -> bool:
        """The attitude changed less than ``steady_deg`` over the last ``steady_scans`` scans."""
        recent = self._recent_attitudes
        if len(recent) <= self.config.steady_scans:
            return False
        limit = math.radians(self.config.steady_deg)
        return all(tilt_angle(recent[0], a) < limit for a in recent[1:])

    def _constant_velocity(self, t: float) -> np.ndarray | None:
        if self._last_pose is None or self._last_stamp is None:
            return None
        delta = self._velocity * max(t - self._last_stamp, 0.0)
        imu_yaw = self.imu.heading_delta(self._last_stamp, t) if self.imu_active else None
        if imu_yaw is not None:
            delta[2] = imu_yaw
        return compose(self._last_pose, delta)

    def _predict(self, t: float, odom: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cfg = self.config
        assert self._last_pose is not None and self._last_stamp is not None
        dt = max(t - self._last_stamp, 0.0)
        if odom is not None and self._last_odom is not None:
            delta = between(self._last_odom, odom)
            have_odom = True
        else:
            delta = self._velocity * dt
            have_odom = False
        imu_yaw = self.imu.heading_delta(self._last_stamp, t) if self.imu_active else None
        if imu_yaw is not None:
            delta = delta.copy()
            delta[2] = imu_yaw
        predicted = compose(self._last_pose, delta)
        dist = math.hypot(delta[0], delta[1])
        sxy = cfg.odom_sigma_xy + cfg.odom_sigma_xy_per_m * dist
        syaw = cfg.odom_sigma_yaw + cfg.odom_sigma_yaw_per_rad * abs(delta[2])
        if not have_odom:
            sxy *= 10.0  # a constant-velocity guess is a weak prior
            if imu_yaw is None:
                syaw *= 10.0
        if imu_yaw is not None:
            syaw = min(syaw, math.radians(0.5) + 0.02 * abs(delta[2]))
        # prior in the map frame: rotate the body-frame xy covariance
        r = rot(self._last_pose[2])
        cov = np.zeros((3, 3))
        cov[:2, :2] = r @ np.diag([sxy**2, sxy**2]) @ r.T
        cov[2, 2] = syaw**2
        return predicted, np.linalg.inv(cov), delta

    def _finish_scan(self, t: float, pose: np.ndarray, odom: np.ndarray | None, start: float,
                     append: bool = True) -> None:
        if append:
            self.scans.append(ScanRecord(t, self.keyframes[-1].index, np.zeros(3), "first"))
        if self._last_pose is not None and self._last_stamp is not None and t > self._last_stamp:
            self._velocity = between(self._last_pose, pose) / (t - self._last_stamp)
        self._last_pose = pose
        self._last_stamp = t
        self._last_odom = odom
        self.stats.scans += 1
        self.stats.scan_times_ms.append((time.perf_counter() - start) * 1000.0)

    # ------------------------------------------------------------------ keyframes

    def _new_keyframe(self, scan: LaserScan, pts: np.ndarray, t: float, pose: np.ndarray,
                      odom: np.ndarray | None, result: Any, first: bool = False,
                      dynamic: np.ndarray | None = None, sources: frozenset[int] = frozenset(),
                      beams: tuple[np.ndarray | None, np.ndarray | None] = (None, None)) -> None:
        cfg = self.config
        index = self.graph.add_node(pose)
        attitude = self.imu.attitude() if self.imu_active else None
        kf_pts, kf_normals = self._keyframe_geometry(scan, pts, *beams)
        kf = Keyframe(index, len(self.scans), t, kf_pts, kf_normals, scan, odom, attitude,
                      self._travelled, dynamic, sources)
        self.keyframes.append(kf)
        self._update_free_space([kf])
        self.stats.keyframes += 1
        if not first:
            prev = self.keyframes[-2]
            self._add_chain_factors(prev, kf, result)
            if cfg.loop_closure and len(self.keyframes) % cfg.loop_every == 0:
                self._try_loop_closure(kf)
            self._since_opt += 1
            if self._pending_loops and self._since_opt >= cfg.optimize_every:
                self.optimize()
        self._rebuild_submap()

    def _add_chain_factors(self, prev: Keyframe, kf: Keyframe, result: Any) -> None:
        cfg = self.config
        p_prev = self.graph.poses[prev.index]
        p_new = self.graph.poses[kf.index]
        z = between(p_prev, p_new)
        # registration factor: ICP information (map frame) moved to the previous keyframe's frame
        b = np.eye(3)
        b[:2, :2] = rot(p_new[2])  # between-factor errors live in the frame of the measured pose
        if result is not None and np.any(result.information):
            info_world = result.information * cfg.registration_info_scale
            info_rel = b.T @ info_world @ b
            cov = np.linalg.inv(info_rel + 1e-6 * np.eye(3))
        else:
            cov = np.diag([0.1**2, 0.1**2, math.radians(5) ** 2])
        cov = cov + np.diag([cfg.registration_floor_xy**2] * 2 + [cfg.registration_floor_yaw**2])
        self.graph.add_factor(Factor(prev.index, kf.index, z, np.linalg.inv(cov), "registration"))
        if cfg.use_odometry and prev.odom is not None and kf.odom is not None:
            zo = between(prev.odom, kf.odom)
            dist = math.hypot(zo[0], zo[1])
            sxy = cfg.odom_sigma_xy + cfg.odom_sigma_xy_per_m * dist
            syaw = cfg.odom_sigma_yaw + cfg.odom_sigma_yaw_per_rad * abs(zo[2])
            info = np.diag([1 / sxy**2, 1 / sxy**2, 1 / syaw**2])
            disagreement = between(z, zo)
            if result is not None and (math.hypot(disagreement[0], disagreement[1]) > cfg.odom_reject_sigmas * sxy
                                       or abs(disagreement[2]) > cfg.odom_reject_sigmas * syaw):
                # stale or slipping odometry contradicts a good registration: leave it out
                self.stats.odometry_rejected += 1
            else:
                self.graph.add_factor(Factor(prev.index, kf.index, zo, info, "odometry", "cauchy", 2.0))
                self.stats.odometry_factors += 1
        if self.imu_active:
            yaw = self.imu.yaw_delta(prev.stamp, kf.stamp)
            if yaw is not None:
                dyaw, var = yaw
                # heading only: x, y left free (tiny information keeps the block positive definite)
                zi = np.array([z[0], z[1], dyaw])
                info = np.diag([1e-6, 1e-6, 1.0 / max(var, 1e-8)])
                self.graph.add_factor(Factor(prev.index, kf.index, zi, info, "imu"))
                self.stats.imu_factors += 1

    def _rebuild_submap(self) -> None:
        cfg = self.config
        self._submap = self._keyframe_submap(self.keyframes[-cfg.submap_keyframes:][::-1])
        self._submap_field = None

    def _keyframe_submap(self, keyframes: list[Keyframe]) -> PointSubmap:
        """Keyframe points and normals moved to the map frame (earlier keyframes in the list win a voxel)."""
        pts, nrm = [], []
        for kf in keyframes:
            pose = self.graph.poses[kf.index]
            pts.append(transform_points(pose, kf.points))
            nrm.append(kf.normals @ rot(pose[2]).T)
        return PointSubmap.from_parts(np.vstack(pts), np.vstack(nrm), voxel=self.config.submap_voxel)

    # ------------------------------------------------------------------ loop closure

    def _try_loop_closure(self, kf: Keyframe) -> None:
        cfg = self.config
        poses = self.graph.poses
        here = poses[kf.index]
        travelled = np.array([k.travelled for k in self.keyframes])
        eligible = np.flatnonzero(travelled < kf.travelled - cfg.loop_min_gap_m)
        if eligible.size == 0:
            return
        d = np.hypot(poses[eligible, 0] - here[0], poses[eligible, 1] - here[1])
        near = eligible[d < cfg.loop_search_radius]
        if near.size == 0:
            return
        cand = int(near[np.argmin(d[d < cfg.loop_search_radius])])
        self.stats.loop_attempts += 1
        field_, submap = self._loop_submap(cand)
        score, guess = correlative_search(
            field_, kf.points, here, window_xy=cfg.loop_window_xy,
            window_yaw=math.radians(cfg.loop_window_yaw_deg),
        )
        if score < cfg.loop_min_score:
            return
        result = icp_point_to_line(
            kf.points, submap, guess, max_iterations=30, max_distance=0.3, min_distance=0.1,
            huber=cfg.icp_huber, sigma=cfg.icp_sigma,
        )
        if result.inlier_fraction < cfg.loop_min_inliers or math.hypot(*(result.pose[:2] - guess[:2])) > 0.3:
            return
        eig = np.linalg.eigvalsh(result.information[:2, :2])
        if eig[0] < cfg.loop_min_conditioning * eig[1]:
            self.stats.loops_degenerate += 1  # a corridor: no constraint along it
            return
        gap = kf.travelled - self.keyframes[cand].travelled
        correction = between(here, result.pose)
        if (math.hypot(correction[0], correction[1]) > cfg.loop_max_correction_m + cfg.loop_drift_per_m * gap
                or abs(correction[2]) > math.radians(cfg.loop_max_correction_deg + cfg.loop_drift_deg_per_m * gap)):
            self.stats.loops_inconsistent += 1
            return
        center = self.keyframes[cand].index
        z = between(poses[center], result.pose)
        self.loop_log.append((kf.index, center, between(here, result.pose), score, result.inlier_fraction,
                              np.linalg.eigvalsh(result.information[:2, :2])))
        info = np.diag([1 / cfg.loop_sigma_xy**2] * 2 + [1 / cfg.loop_sigma_yaw**2])
        self.graph.add_factor(Factor(center, kf.index, z, info, "loop", "cauchy", cfg.loop_kernel_scale))
        self.stats.loop_closures += 1
        self._pending_loops += 1

    def _loop_submap(self, cand: int) -> tuple[LikelihoodField, PointSubmap]:
        cfg = self.config
        key = cand
        cached = self._loop_fields.get(key)
        if cached is not None:
            return cached
        lo, hi = max(0, cand - cfg.loop_submap_half), min(len(self.keyframes), cand + cfg.loop_submap_half + 1)
        submap = self._keyframe_submap(self.keyframes[lo:hi])
        built = (LikelihoodField(submap.points, resolution=0.1, sigma=0.15), submap)
        self._loop_fields[key] = built
        return built

    # ------------------------------------------------------------------ back end

    def optimize(self, iterations: int = 15) -> None:
        if len(self.graph) < 2:
            return
        self._scale_anchor = None  # the anchor's pose moves with the graph
        self._end_scale_run()
        last = self.keyframes[-1].index
        before = self.graph.poses[last].copy()
        report = self.graph.optimize(iterations=iterations, backend=self.config.backend)
        self.stats.optimizations += 1
        self.stats.loops_rejected_by_kernel = report.downweighted
        self._pending_loops = 0
        self._since_opt = 0
        self._loop_fields.clear()
        # carry the live pose with its keyframe
        if self._last_pose is not None:
            offset = between(before, self._last_pose)
            self._last_pose = compose(self.graph.poses[last], offset)
        self._free_space = None  # the rays moved with their keyframes; the recent ones are enough
        self._update_free_space(self.keyframes[-2 * self.config.submap_keyframes:])
        self._rebuild_submap()

    def finish(self) -> None:
        """Final optimisation (call once after the last scan)."""
        if self.config.loop_closure and self.stats.loop_closures:
            self.optimize(iterations=30)

    def trajectory(self) -> np.ndarray:
        """(N, 3) optimised pose of every scan, in input order."""
        out = np.zeros((len(self.scans), 3))
        poses = self.graph.poses
        for k, rec in enumerate(self.scans):
            out[k] = compose(poses[rec.keyframe], rec.offset)
        return out

    def stamps(self) -> np.ndarray:
        return np.array([rec.stamp for rec in self.scans])

    def build_map(self) -> LogOddsGrid:
        """The occupancy grid of every keyframe at its graph pose. Between optimisations the poses of
        the keyframes already in it do not move, so the last grid is extended with the new keyframes
        (the same grid, cell for cell, as a rebuild: the same scans in the same order); after one it
        is rebuilt. The caller gets a copy."""
        cfg = self.config
        cached = self._map_cache
        if cached is None or cached[0] != self.stats.optimizations or cached[1] > len(self.keyframes):
            grid = LogOddsGrid(cfg.map_resolution, max_hit_range=cfg.map_max_range)
            start = 0
        else:
            grid, start = cached[2], cached[1]
        for kf in self.keyframes[start:]:
            p = compose(self.graph.poses[kf.index], self.lidar_offset)
            grid.insert_scan(Pose2D(float(p[0]), float(p[1]), float(p[2])), kf.scan, no_hit=kf.dynamic)
        self._map_cache = (self.stats.optimizations, len(self.keyframes), grid)
        return grid.copy()

    def metrics(self) -> dict[str, Any]:
        s = self.stats
        times = np.array(s.scan_times_ms) if s.scan_times_ms else np.zeros(1)
        return {
            "scans": s.scans,
            "keyframes": s.keyframes,
            "registered": s.registered,
            "failures": s.tilt_failures + s.registration_failures,
            "tilt_failures": s.tilt_failures,
            "registration_failures": s.registration_failures,
            "degraded_spells": s.degraded_spells,
            "degraded_scans": s.degraded_scans,
            "degraded_now": self._degraded,
            "recoveries": s.recoveries,
            "degenerate_scans": s.degenerate_scans,
            "source_keyframes": s.source_keyframes,
            "axial_limited": s.axial_limited,
            "submap_restarts": s.submap_restarts,
            "odometry_scale": self._odom_scale,
            "odometry_scale_samples": len(self._scale_samples) + len(self._scale_runs) + (self._scale_run is not None),
            "odometry_scale_travel_m": sum(o for _, o in self._scale_runs) + (self._scale_run.odometry if self._scale_run else 0.0),
            "dynamic_returns": s.dynamic_returns,
            "floor_points_dropped": s.floor_points,
            "loop_attempts": s.loop_attempts,
            "loop_closures": s.loop_closures,
            "loops_degenerate": s.loops_degenerate,
            "loops_inconsistent": s.loops_inconsistent,
            "loops_downweighted": s.loops_rejected_by_kernel,
            "optimizations": s.optimizations,
            "imu_factors": s.imu_factors,
            "odometry_factors": s.odometry_factors,
            "odometry_rejected": s.odometry_rejected,
            "imu_used": self.imu_active,
            "tilt_test": self.config.policy == "adaptive" and self.config.theta_deg is not None and self.imu_active,
            "scan_time_ms": {
                "median": float(np.median(times)),
                "p90": float(np.percentile(times, 90)),
                "p99": float(np.percentile(times, 99)),
                "max": float(times.max()),
            },
            "notes": list(s.notes),
        }


__all__ = ["EngineConfig", "GraphSlamEngine", "wrap"]
