"""PNG drawings: a world's top view and floor profile, a snapshot's scan points (matplotlib, Agg)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from trenchbot.core.fileio import atomic_savefig
from trenchbot.sim.scene import Scene


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _rect_outline(rect: np.ndarray) -> np.ndarray:
    cx, cy, hl, hw, yaw = rect[:5]
    c, s = math.cos(yaw), math.sin(yaw)
    corners = np.array([[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw], [-hl, -hw]])
    return corners @ np.array([[c, s], [-s, c]]) + [cx, cy]


def plot_world(scene: Scene, out: str | Path) -> None:
    plt = _pyplot()
    r = scene.raster
    world = scene.world
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(14, 8), gridspec_kw={"height_ratios": [3, 1]})
    extent = (r.origin[0] - r.resolution / 2, r.origin[0] + (r.height.shape[1] - 0.5) * r.resolution,
              r.origin[1] - r.resolution / 2, r.origin[1] + (r.height.shape[0] - 0.5) * r.resolution)
    floor = np.ma.masked_invalid(r.height)
    im = ax.imshow(floor, origin="lower", extent=extent, cmap="terrain", interpolation="nearest")
    fig.colorbar(im, ax=ax, label="floor height (m)", shrink=0.7)
    sand = np.ma.masked_less_equal(r.slip, 0.01)
    ax.imshow(sand, origin="lower", extent=extent, cmap="Oranges", alpha=0.35, interpolation="nearest")
    water = np.ma.masked_less_equal(r.water, 0.0)
    ax.imshow(water, origin="lower", extent=extent, cmap="Blues", alpha=0.7, vmin=0, interpolation="nearest")
    ax.contour(np.linspace(extent[0], extent[1], r.clearance.shape[1]), np.linspace(extent[2], extent[3], r.clearance.shape[0]),
               r.clearance, levels=[0.0], colors="k", linewidths=1.5)
    colours = {"bracket": "tab:gray", "hanging": "tab:purple", "obstacle": "tab:red"}
    for rect, label in zip(scene.blockers.rects, scene.blockers.labels, strict=True):
        kind = label.split()[0]
        poly = _rect_outline(rect)
        ax.fill(poly[:, 0], poly[:, 1], color=colours.get(kind, "tab:red"), alpha=0.8, lw=0)
    for m in scene.moving:
        x, y, _, _ = m.pose(0.0)
        ax.plot(x, y, "o", color="tab:pink", ms=8, mec="k")
    for hx, hy, *_ in scene.hot_spots:
        ax.plot(hx, hy, "*", color="tab:orange", ms=12, mec="k")
    for src in world.gas.sources:
        gx, gy = scene.channels[src.channel].to_world(src.at, 0.0)
        ax.plot(gx, gy, "^", color="gold", ms=9, mec="k")
    sx, sy, syaw = scene.start_pose()
    ax.arrow(sx, sy, 0.4 * math.cos(syaw), 0.4 * math.sin(syaw), width=0.05, color="tab:green")
    ax.set_aspect("equal")
    ax.set_title(f"{world.name}: top view (grey brackets, purple hanging cables, red obstacles, pink moving, "
                 "blue water, orange sand, star hot spot, triangle gas)", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    main = scene.main
    ax2.plot(main.s, main.heights[:, main.d.size // 2], lw=0.8, label="floor at the centre line")
    ax2.plot(main.s, main.heights.min(axis=1), lw=0.5, alpha=0.6, label="lowest across")
    ax2.plot(main.s, main.heights.max(axis=1), lw=0.5, alpha=0.6, label="highest across")
    ax2.plot(main.s, main.base, "k--", lw=0.8, label="slopes and steps")
    ax2.set_xlabel("arc length along the main trench (m)")
    ax2.set_ylabel("z (m)")
    ax2.legend(fontsize=7, loc="best")
    ax2.set_title("floor profile", fontsize=9)
    fig.tight_layout()
    atomic_savefig(fig, out, dpi=110)
    plt.close(fig)


def plot_snapshot(snap: Any, out: str | Path) -> dict[str, Any]:
    """Raw scan points; with the perception plugins ``pseudo-laser-paper`` and ``scan-fusion``
    registered, also the pseudo-laser and fused points. Returns what was drawn."""
    plt = _pyplot()
    from trenchbot.core.context import RuntimeContext
    from trenchbot.core.errors import TrenchbotError
    from trenchbot.core.messages import Attitude, AttitudeEstimate, FusedScan, Header, LaserScan
    from trenchbot.core.plugin import PluginKind
    from trenchbot.core.registry import default_registry

    drawn: dict[str, Any] = {"raw_points": int(snap.scan.valid_mask.sum())}
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 5.5), gridspec_kw={"width_ratios": [1.4, 1]})
    pts = snap.scan.points()
    ax.scatter(pts[:, 0], pts[:, 1], s=4, c="tab:blue", label=f"LIDAR raw ({len(pts)})")
    reg = default_registry()
    names = {e.name for e in reg.entries() if e.kind is PluginKind.PERCEPTION}
    if "pseudo-laser-paper" in names and "scan-fusion" in names:
        try:
            ctx = RuntimeContext(robot=snap.robot)
            pseudo_cls = reg.get(PluginKind.PERCEPTION, "pseudo-laser-paper")
            fusion_cls = reg.get(PluginKind.PERCEPTION, "scan-fusion")
            pseudo = pseudo_cls({}, context=ctx, instance_id="pseudo-laser")
            fusion = fusion_cls({}, context=ctx, instance_id="fusion")
            pseudo.setup()
            fusion.setup()
            # the attitude an ideal filter would report at this pose (the paper's live pitch beta)
            stamp = snap.depth.header.stamp
            attitude = AttitudeEstimate(Header(stamp, "imu"), Attitude(snap.pose.roll, snap.pose.pitch, 0.0), 0.0)
            pseudo_scans: list[LaserScan] = []
            for msg in [attitude, snap.depth]:
                for o in pseudo.process(msg):
                    if isinstance(o, LaserScan):
                        pseudo_scans.append(o)
            fused: list[FusedScan] = []
            for msg in [*pseudo_scans, snap.scan]:  # the pseudo scan must exist before the LIDAR scan is fused
                for o in fusion.process(msg):
                    if isinstance(o, FusedScan):
                        fused.append(o)
            if pseudo_scans:
                pp = pseudo_scans[-1].points()
                ax.scatter(pp[:, 0], pp[:, 1], s=8, c="tab:orange", marker="x", label=f"pseudo-laser ({len(pp)})")
                drawn["pseudo_points"] = len(pp)
            if fused:
                fp = fused[-1].scan.points()
                ax.scatter(fp[:, 0], fp[:, 1], s=14, facecolors="none", edgecolors="tab:green", label=f"fused ({len(fp)})")
                drawn["fused_points"] = len(fp)
            pseudo.close()
            fusion.close()
        except (TrenchbotError, TypeError, ValueError, AttributeError) as exc:
            drawn["perception_error"] = f"{type(exc).__name__}: {exc}"
    else:
        drawn["perception"] = "pseudo-laser-paper / scan-fusion not registered: raw points only"
    ax.plot(0, 0, "k^", ms=8)
    ax.set_aspect("equal")
    ax.set_xlim(-3, 6)
    ax.set_ylim(-2, 2)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    p = snap.pose
    ax.set_title(f"scan in the laser frame; pose ({p.x:.2f}, {p.y:.2f}, yaw {math.degrees(p.yaw):.1f} deg, "
                 f"pitch {math.degrees(p.pitch):.1f} deg)", fontsize=9)
    depth = np.ma.masked_invalid(snap.depth.depth)
    im = ax2.imshow(depth, cmap="viridis")
    fig.colorbar(im, ax=ax2, label="depth z (m)", shrink=0.8)
    ax2.set_title("depth image (optical frame)", fontsize=9)
    fig.tight_layout()
    atomic_savefig(fig, out, dpi=100)
    plt.close(fig)
    return drawn
