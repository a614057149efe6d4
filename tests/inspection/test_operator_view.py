"""The operator view: the Figure 16 layout, a rerun recording with every panel's entities, live serving."""

from __future__ import annotations

import shutil
import socket
import subprocess
from pathlib import Path

import numpy as np
import pytest
from inspection_support import inspection_profile, registry_with_fakes
from trenchbot.core.messages import OccupancyGrid, Pose2D
from trenchbot.core.profile import validate_profile
from trenchbot.core.runtime import Runtime

ENV = {"gas": [["CH4", 4.0, 14.0, 0.8]], "hot_spots": [[2.0, 30.0, 0.5]], "water": [[6.0, 9.0, 0.08]], "depth": True}
MISSION = {"length_m": 8.0, "checkpoint_every_m": 3.0, "checkpoint_sample_s": 1.0, "hold_timeout_s": 3.0,
           "on_hold_timeout": "continue"}


def run_with_view(out: Path, view: dict) -> Runtime:
    registry = registry_with_fakes()
    profile = inspection_profile(ENV, MISSION, duration=50.0)
    profile["observers"]["view"] = {"type": "operator-view", "params": view}
    runtime = Runtime(validate_profile(profile, registry=registry), registry=registry, output_dir=out)
    runtime.run()
    return runtime


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_layout_follows_figure_16() -> None:
    from trenchbot.plugins.inspection.operator_view import figure16_blueprint

    root = figure16_blueprint().root_container
    left, middle, right = root.contents
    assert [v.name for v in left.contents] == ["Infrared", "Depth", "HD camera"]  # the three videos
    gas_grid, water, log = middle.contents
    assert {v.origin for v in gas_grid.contents} == {f"plots/gas/{q}" for q in ("o2", "ch4", "co", "h2s")}
    assert water.origin == "plots/water" and log.origin == "alarms"  # gas and wading in the middle
    assert [v.origin for v in right.contents] == ["map", "plots/temperature", "status"]  # map top right


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("view")
    return run_with_view(out, {"serve": False}), out


def test_the_recording_holds_every_panel(recorded) -> None:
    runtime, out = recorded
    assert runtime.summary.status == "completed" and not runtime.summary.observer_errors
    rrd = out / "inspection" / "operator.rrd"
    assert rrd.stat().st_size > 10_000
    rerun_cli = shutil.which("rerun")
    if rerun_cli is None:
        pytest.skip("the rerun CLI (from rerun-sdk) is not on PATH")
    verify = subprocess.run([rerun_cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr[-1000:]
    printed = subprocess.run([rerun_cli, "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=60)
    text = printed.stdout + printed.stderr
    for entity in ("/camera/ir", "/camera/depth", "/camera/hd", "/plots/gas/ch4/value", "/plots/gas/ch4/ch4_warning",
                   "/plots/water/value", "/plots/temperature/ir_max", "/map/robot", "/map/anomalies", "/map/route",
                   "/alarms", "/status"):
        assert entity in text, entity


def test_alarms_reach_the_view_and_the_status(recorded) -> None:
    runtime, _ = recorded
    view = runtime.instances["view"]
    rules = {a[2].split()[0] for a in view._anomalies}
    assert {"ch4", "ir_hotspot", "water_depth"} <= rules
    assert view._max_ir > 40.0
    assert runtime.summary.as_dict()["operator_view"]["url"] is None  # not served


def test_memory_sink(tmp_path: Path) -> None:
    runtime = run_with_view(tmp_path, {"sink": "memory", "serve": False})
    assert len(runtime.instances["view"].memory.drain_as_bytes()) > 10_000
    assert not (tmp_path / "inspection" / "operator.rrd").exists()


def test_live_serving_on_localhost_beside_the_file(tmp_path: Path) -> None:
    grpc, web = free_port(), free_port()
    runtime = run_with_view(tmp_path, {"serve": True, "grpc_port": grpc, "web_port": web})
    view = runtime.instances["view"]
    assert view.url is not None and view.url.startswith(f"rerun+http://127.0.0.1:{grpc}")
    assert (tmp_path / "inspection" / "operator.rrd").stat().st_size > 10_000


class FakeRec:
    def __init__(self) -> None:
        self.logged: list[tuple[str, object]] = []

    def log(self, path: str, item: object, **_kw: object) -> None:
        self.logged.append((path, item))


class FakeSlam:
    def __init__(self, grid: OccupancyGrid) -> None:
        self.grid = grid

    def map(self) -> OccupancyGrid:
        return self.grid


@pytest.mark.parametrize("seed", [3, 8])
def test_the_size_budget_and_full_rate(tmp_path: Path, seed: int) -> None:
    """The default decimates images (rate, resolution, JPEG) and logs the map only when it changed."""
    runs = {}
    for full in (False, True):
        registry = registry_with_fakes()
        profile = inspection_profile(ENV, MISSION, duration=50.0, seed=seed)
        profile["observers"]["view"] = {"type": "operator-view",
                                        "params": {"serve": False, "full_rate": full, "map_every_s": 1.0}}
        out = tmp_path / f"full-{full}"
        runtime = Runtime(validate_profile(profile, registry=registry), registry=registry, output_dir=out)
        assert runtime.run().status == "completed"
        runs[full] = runtime.instances["view"]
    budget, full = runs[False], runs[True]
    assert 0 < budget.images_logged < full.images_logged  # (sizes: the fakes' images are a few pixels)
    for view, expected in ((budget, [1, 1, 2]), (full, [1, 2, 3])):  # the map: only when changed / every time
        grid = OccupancyGrid(data=np.zeros((6, 8), dtype=np.int8), resolution=0.1, origin=Pose2D(0.0, 0.0, 0.0))
        grid.data[2, 3:6] = 100
        view.rec, view.monitor.slam, view._map_key, view.maps_logged = FakeRec(), FakeSlam(grid), None, 0
        counts = []
        for change in (False, False, True):
            if change:
                grid.data[4, 1] = 100
            view._log_map()
            counts.append(view.maps_logged)
        assert counts == expected
        assert view.rec.logged[-1][0] == "map/occupied" and len(view.rec.logged[-1][1].positions.as_arrow_array()) == 4
    rerun_cli = shutil.which("rerun")
    if rerun_cli is None:
        pytest.skip("the rerun CLI (from rerun-sdk) is not on PATH")
    rrd = tmp_path / "full-False" / "inspection" / "operator.rrd"
    printed = subprocess.run([rerun_cli, "rrd", "print", "--verbose", str(rrd)], capture_output=True, text=True,
                             timeout=120)
    text = printed.stdout + printed.stderr
    assert "DepthImage" in text and "Image" in text
    assert subprocess.run([rerun_cli, "rrd", "verify", str(rrd)], capture_output=True, timeout=60).returncode == 0
