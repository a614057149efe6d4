"""The adapters that run other areas' code as sweep tasks (planners, runtime, SLAM on a real log)."""

from __future__ import annotations

from pathlib import Path

import pytest
from trenchbot.core.errors import ConfigError
from trenchbot.evaluation.adapters.runtime import flatten, run_profile
from trenchbot.evaluation.adapters.slam import run_slam_file
from trenchbot.evaluation.engines import InlineEngine
from trenchbot.evaluation.plan import plan_runs
from trenchbot.evaluation.runner import Sweep
from trenchbot.evaluation.spec import load_spec


def job(tmp_path: Path, **params):
    return {"seed": 0, "run_id": "0" * 64, "artifact_dir": str(tmp_path / "art"), **params}


def test_flatten_keeps_plain_figures():
    assert flatten({"a": 1, "b": {"c": 2.5, "d": float("nan"), "e": [1, 2]}, "f": True}) == {
        "a": 1, "b.c": 2.5, "b.d": None, "f": True}


def test_run_profile_on_the_loopback_profile(tmp_path):
    from trenchbot.core.profile import load_profile

    profile = load_profile("loopback", ["mission.duration_s=2"]).resolved_dict()
    metrics = run_profile(job(tmp_path, profile=profile))
    assert metrics["status"] == "completed" and metrics["sim_time_s"] == pytest.approx(2.0)
    assert metrics["slam.scans"] > 0
    assert (tmp_path / "art" / "summary.json").is_file()


def test_table1_cell_and_movingai_file(shared_data, tmp_path):
    from trenchbot.evaluation.adapters.planners import run_movingai_file, run_table1_cell

    cell = run_table1_cell(job(tmp_path, planner="forward-astar", scene=2, repeats=2))
    assert cell["found"] and cell["inflections"] >= 1 and cell["time_ms"] > 0 and cell["high_risk"] is False
    assert cell["scene_name"] == "sim-posts" and cell["inflections_smoothed"] == cell["inflections"]
    raw = run_table1_cell(job(tmp_path, planner="dijkstra", scene=1, repeats=1, scenes="grid"))
    assert raw["scene_name"] == "L-bend" and raw["found_smoothed"]
    assert raw["inflections_smoothed"] < raw["inflections"]  # the shared smoothing step on the same path
    with pytest.raises(ConfigError, match="scenes must be sim or grid"):
        run_table1_cell(job(tmp_path, planner="dijkstra", scenes="moon"))
    scen = shared_data / "movingai" / "scen" / "maze-32-32-2-even-1.scen"
    files = {"scen": str(scen), "map": str(shared_data / "movingai" / "maps" / "maze-32-32-2.map")}
    metrics = run_movingai_file(job(tmp_path, planner="astar", scen=files, sample=10))
    assert metrics["queries"] == 10 and metrics["optimal_fraction"] == 1.0 and metrics["illegal"] == 0
    assert metrics["found"] == metrics["optimal_matches"] == 10 and metrics["length_ratio_max"] == pytest.approx(1.0)


@pytest.mark.slow
def test_slam_log_on_part_of_the_mit_csail_log(shared_data, tmp_path):
    folder = shared_data / "slam" / "mit-csail"
    lines = (folder / "mit-csail.clf").read_text().splitlines()
    head = [line for line in lines if line.startswith("FLASER")][:300]
    log = tmp_path / "part.clf"
    log.write_text("\n".join(head) + "\n")
    last = float(head[-1].split()[-3])
    rel_lines = [r for r in (folder / "mit-csail.relations").read_text().splitlines()
                 if r.strip() and float(r.split()[1]) <= last]
    relations = tmp_path / "part.relations"
    relations.write_text("\n".join(rel_lines) + "\n")
    metrics = run_slam_file(job(tmp_path, slam="dead-reckoning", log={"log": str(log), "relations": str(relations)}))
    assert metrics["trajectory_poses"] == 300 and metrics["relations.matched"] == len(rel_lines) > 10
    assert 0 < metrics["relations.trans_mean_m"] < 5 and metrics["wall_time_s"] > 0


def test_slam_logs_suite_plans_every_slam_plugin(shared_data):
    from trenchbot.core.plugin import PluginKind
    from trenchbot.core.registry import default_registry

    spec, path = load_spec("suite:slam-logs")
    runs = plan_runs(spec, path)
    assert {r.point["slam"] for r in runs} == set(default_registry().names(PluginKind.SLAM))
    assert set(runs[0].identity["params"]["log"]["files"]) == {"log", "relations"}


@pytest.mark.slow
def test_table2_case_through_the_harness(tmp_path):
    """One case of the controllers' Table 2 experiment, cut at 2 s of simulated time: the plumbing."""
    spec, path = load_spec("suite:table2", ["seeds.count=1", "axes.pair=[1]", "axes.channel_m=[10]",
                                            "axes.fusion.values=[proposed]",
                                            "params.overrides=[mission.duration_s=2]"])
    sweep = Sweep(spec, path, tmp_path / "t2")
    outcome = sweep.run(InlineEngine())
    assert (outcome.planned, outcome.succeeded) == (1, 1), outcome.failures
    result = sweep.store.read_result(sweep.runs[0].run_id)
    metrics = result["metrics"]
    assert metrics["success"] is False and metrics["time_s"] is None  # not arrived: no time to goal
    assert 1.5 <= metrics["elapsed_s"] <= 2.0 and metrics["travelled_m"] > 0
    assert result["identity"]["profile"]["name"] == "bench-nav"
    assert any((tmp_path / "t2" / "artifacts").rglob("map.yaml"))


def test_slam_rough_suite_records_one_bag_per_seed(tmp_path):
    from trenchbot.evaluation.adapters.slam import rough_bag_path, run_fig13_setting

    spec, path = load_spec("suite:slam-rough")
    runs = plan_runs(spec, path)
    assert len(runs) == len(spec.points) * len(spec.seed_list) and len(spec.seed_list) >= 10
    assert "bag_seed" not in runs[0].identity["params"]  # the run's seed picks the recording
    sweep = tmp_path / "sweep"
    art = sweep / "artifacts" / ("0" * 64)
    art.mkdir(parents=True)
    for seed in (3, 4):
        metrics = run_fig13_setting({"seed": seed, "artifact_dir": str(art), "slam": "dead-reckoning",
                                     "bag_duration_s": 3.0})
        assert metrics["ground_truth.poses_scored"] > 10
        assert (rough_bag_path(sweep, 3.0, seed).parent / "done").is_file()
    assert not rough_bag_path(sweep, 3.0, 0).parent.exists()
