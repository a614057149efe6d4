"""The perception chain inside the runtime on the simulated bench: attitude -> pseudo-laser -> fusion -> SLAM."""

from __future__ import annotations

import pytest

pytest.importorskip("trenchbot.sim.devices", reason="the simulator (trenchbot.sim) is not available")

from trenchbot.core.profile import load_profile
from trenchbot.core.runtime import Runtime

CHAINS = {
    "paper": """
perception:
  attitude: {type: attitude-complementary}
  pseudo-laser: {type: pseudo-laser-paper}
  scan-fusion: {type: scan-fusion}
""",
    "geometric-deskew": """
perception:
  attitude: {type: attitude-ekf}
  deskew: {type: lidar-deskew}
  pseudo-laser: {type: pseudo-laser-geometric}
  scan-fusion: {type: scan-fusion, params: {lidar_frame: laser_deskewed}}
""",
}


@pytest.mark.parametrize("chain", sorted(CHAINS))
def test_fused_scans_reach_slam_on_the_bench(tmp_path, chain: str) -> None:
    path = tmp_path / f"bench-{chain}.yaml"
    path.write_text(f"extends: bench-devices\nname: bench-{chain}\nmission: {{duration_s: 1.5}}\n{CHAINS[chain]}")
    runtime = Runtime(load_profile(path))
    summary = runtime.run()
    assert summary.status == "completed", summary.error
    counts = summary.messages
    stages = dict(runtime.perception)
    lidar_scans = counts["lidar"]
    assert lidar_scans >= 14
    assert counts["scan-fusion"] == lidar_scans  # one FusedScan per LIDAR revolution
    assert counts["attitude"] == counts["imu"]
    fusion = stages["scan-fusion"].stats()
    assert fusion["fused_with_depth"] >= lidar_scans - 1  # the first scan may precede the first depth frame
    assert fusion["stale_pseudo"] == 0
    assert stages["pseudo-laser"].stats()["frames_with_attitude"] >= counts["depth"] - 1
    if "deskew" in stages:
        assert stages["deskew"].stats()["corrected"] == lidar_scans
        assert fusion["ignored_scans"] == lidar_scans  # the raw scans, fused only once de-skewed
    assert runtime.slam is not None and len(runtime.slam.trajectory()) == lidar_scans
