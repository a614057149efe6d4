"""`trenchbot plan` (MovingAI and ROS maps), `trenchbot eval movingai` and `trenchbot eval table1`."""

from __future__ import annotations

import json
import math

import numpy as np
from trenchbot.core.cli import main
from trenchbot.core.mapio import save_map
from trenchbot.core.messages import OccupancyGrid, Pose2D

KEYS = {"query", "start", "goal", "found", "length", "optimal", "time_ms", "expanded", "inflections", "path"}


def test_plan_scen_writes_one_record_per_query(movingai, tmp_path, capsys):
    out = tmp_path / "r.jsonl"
    rc = main(["plan", str(movingai / "maps" / "arena.map"), "--scen", str(movingai / "scen" / "arena.map.scen"),
               "--planner", "astar", "--limit", "25", "--out", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "25/25 found, 25 at the optimum" in printed and "0 illegal" in printed
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["query"] for r in records] == list(range(25))
    for r in records:
        assert set(r) >= KEYS
        assert math.isclose(r["length"], r["optimal"], rel_tol=1e-5)
        path = np.array(r["path"])
        assert path[0].tolist() == r["start"] and path[-1].tolist() == r["goal"]
        assert (np.abs(np.diff(path, axis=0)).max(axis=1) == 1).all()


def test_plan_scen_with_params_and_json(movingai, capsys):
    rc = main(["plan", str(movingai / "maps" / "den312d.map"), "--scen", str(movingai / "scen" / "den312d.map.scen"),
               "-p", "forward-astar", "--set", "risk_margin_cells=0", "--sample", "10", "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["planner"] == "forward-astar" and summary["queries"] == 10 and summary["illegal"] == 0


def test_plan_errors_are_one_line(movingai, tmp_path, capsys):
    arena = str(movingai / "maps" / "arena.map")
    assert main(["plan", arena, "--scen", str(movingai / "scen" / "arena.map.scen"), "--set", "bogus=1"]) == 2
    assert "bogus: unknown key" in capsys.readouterr().err
    assert main(["plan", arena, "--scen", str(movingai / "scen" / "arena.map.scen"), "--set", "noequals"]) == 2
    assert main(["plan", arena]) == 2
    assert "needs --scen" in capsys.readouterr().err
    assert main(["plan", str(tmp_path / "nope.map"), "--scen", arena]) == 2
    bad = tmp_path / "bad.scen"
    bad.write_text("version 1\n0\tarena.map\t49\t49\t1\t1\n")
    assert main(["plan", arena, "--scen", str(bad)]) == 2
    assert "bad.scen:2: expected 9 fields" in capsys.readouterr().err
    wrong = tmp_path / "wrong.scen"
    wrong.write_text("version 1\n0\tarena.map\t30\t30\t1\t1\t2\t2\t1.41\n")
    assert main(["plan", arena, "--scen", str(wrong)]) == 2
    assert main(["plan", arena, "--scen", str(movingai / "scen" / "arena.map.scen"), "-p", "nosuch"]) != 0


def test_plan_scen_reports_invalid_queries_as_not_found(movingai, tmp_path, capsys):
    scen = tmp_path / "odd.scen"
    scen.write_text("version 1\n0\tarena.map\t49\t49\t0\t0\t5\t5\t7.07\n0\tarena.map\t49\t49\t1\t60\t5\t5\t7.07\n")
    out = tmp_path / "odd.jsonl"
    assert main(["plan", str(movingai / "maps" / "arena.map"), "--scen", str(scen), "--out", str(out)]) == 0
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert not records[0]["found"] and "StartOccupied" in records[0]["reason"]
    assert not records[1]["found"] and "OutOfBounds" in records[1]["reason"]


def _ros_map(tmp_path):
    data = np.zeros((40, 100), dtype=np.int8)
    data[0, :] = data[-1, :] = 100
    data[:, 0] = data[:, -1] = 100
    data[:28, 50] = 100
    data[5:8, 70:75] = -1
    return save_map(OccupancyGrid(0.05, Pose2D(0.0, 0.0, 0.0), data), tmp_path / "trench.yaml")


def test_plan_ros_map_with_png(tmp_path, capsys):
    yaml_path = _ros_map(tmp_path)
    png = tmp_path / "plan.png"
    rc = main(["plan", str(yaml_path), "--start", "0.5,1.0", "--goal", "4.5,1.0", "-p", "forward-astar",
               "--png", str(png), "--json"])
    assert rc == 0
    out = capsys.readouterr().out
    summary = json.loads(out[: out.rindex("}") + 1])
    assert summary["found"] and summary["corner_cuts"] == 0 and summary["min_clearance_m"] > 0.15
    assert png.stat().st_size > 1000 and png.read_bytes()[:4] == b"\x89PNG"
    xs = [p[0] for p in summary["path"]]
    assert min(xs) >= 0.0 and max(xs) <= 5.0


def test_plan_ros_map_bad_points(tmp_path, capsys):
    yaml_path = str(_ros_map(tmp_path))
    assert main(["plan", yaml_path, "--start", "0.5,1.0"]) == 2
    assert main(["plan", yaml_path, "--start", "0.5;1", "--goal", "4.5,1.0"]) == 2
    assert main(["plan", yaml_path, "--start", "9.5,1.0", "--goal", "4.5,1.0"]) == 1
    assert "outside the map" in capsys.readouterr().err
    assert main(["plan", yaml_path, "--start", "2.5,0.5", "--goal", "4.5,1.0"]) == 1
    assert "start" in capsys.readouterr().err
    sealed = tmp_path / "sealed.yaml"
    data = np.zeros((20, 40), dtype=np.int8)
    data[:, 20] = 100
    save_map(OccupancyGrid(0.05, Pose2D(), data), sealed)
    assert main(["plan", str(sealed), "--start", "0.3,0.5", "--goal", "1.7,0.5"]) == 1
    assert "no path" in capsys.readouterr().out


def test_eval_movingai_on_a_small_copy(movingai, tmp_path, capsys):
    (tmp_path / "maps").mkdir()
    (tmp_path / "scen").mkdir()
    for name in ("arena.map", "maze-32-32-2.map"):
        (tmp_path / "maps" / name).write_bytes((movingai / "maps" / name).read_bytes())
    for name in ("arena.map.scen", "maze-32-32-2-even-1.scen"):
        (tmp_path / "scen" / name).write_bytes((movingai / "scen" / name).read_bytes())
    assert main(["eval", "movingai", "--data", str(tmp_path), "--sample", "30"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and not any("FAIL" in line for line in lines)
    assert main(["eval", "movingai", "--data", str(tmp_path / "maps")]) == 2


def test_eval_table1_small(tmp_path, capsys):
    out = tmp_path / "t1.json"
    assert main(["eval", "table1", "--seeds", "2", "--repeats", "1", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "forward-astar" in text and "11.78" in text  # the paper's figure beside ours
    table = json.loads(out.read_text())
    assert len(table["rows"]) == 12
    for row in table["rows"]:
        assert row["own"]["found"] == row["own"]["runs"]
        if row["planner"] == "forward-astar":
            assert row["own"]["corner_cuts"] == 0 and row["own"]["risk"] == "low"
    sizes = {tuple(s["size_cells"]) for s in table["scenes"]}
    assert len(sizes) == 1 and len({tuple(s["start"]) for s in table["scenes"]}) == 1
    assert table["source"] == "sim"


def test_eval_table1_grid_scenes_and_bad_source(capsys):
    assert main(["eval", "table1", "--scenes", "grid", "--seeds", "1", "--repeats", "1"]) == 0
    assert "scenes (grid): L-bend, S-bend, junctions" in capsys.readouterr().out
    assert main(["eval", "table1", "--scenes", "moon"]) == 2
