"""`trenchbot plan` (MovingAI and ROS maps), `trenchbot eval movingai` and `trenchbot eval table1` (suite shortcuts)."""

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


def test_eval_movingai_is_the_suite_on_one_file_and_resumes(movingai, tmp_path, capsys):
    (tmp_path / "maps").mkdir()
    (tmp_path / "scen").mkdir()
    (tmp_path / "maps" / "maze-32-32-2.map").write_bytes((movingai / "maps" / "maze-32-32-2.map").read_bytes())
    scen = "maze-32-32-2-even-1.scen"
    (tmp_path / "scen" / scen).write_bytes((movingai / "scen" / scen).read_bytes())
    out = tmp_path / "sweep"
    args = ["eval", "movingai", "--data", str(tmp_path), "--sample", "30", "--out", str(out), "-j", "1", "-q"]
    assert main(args) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert len(lines) == 2 and not any("FAIL" in line for line in lines)
    assert lines[0].startswith("astar") and "30 queries  found     30  optimal     30" in lines[0]
    assert "2 runs planned: 0 already done, 2 finished" in captured.err
    manifest = json.loads((out / "sweep.json").read_text())
    assert manifest["spec"]["suite"] == "planners-movingai" and (out / "report" / "summary.md").is_file()
    assert main(args) == 0  # resumed: nothing left to run, the same lines
    again = capsys.readouterr()
    assert "2 runs planned: 2 already done, 0 finished" in again.err and again.out.splitlines() == lines
    # improved A* cuts corners: illegal MovingAI paths, exit status 1
    assert main([*args, "-p", "improved-astar"]) == 1
    assert "FAIL" in capsys.readouterr().out
    assert main(["eval", "movingai", "--data", str(tmp_path / "maps"), "--out", str(out)]) == 2
    assert "no .scen files" in capsys.readouterr().err
    assert main([*args, "--set", "bogus=1"]) == 2
    # a malformed map fails that run (an error record, retried next time): shown, exit status 1
    bad = tmp_path / "bad"
    (bad / "scen").mkdir(parents=True)
    (bad / "maps").mkdir()
    (bad / "maps" / "maze-32-32-2.map").write_text("type octile\nheight many\n")
    (bad / "scen" / "off.scen").write_text("version 1\n0\tmaze-32-32-2.map\t32\t32\t1\t1\t2\t2\t1.41\n")
    assert main(["eval", "movingai", "--data", str(bad), "--out", str(tmp_path / "bad-sweep"), "-p", "astar",
                 "-j", "1", "-q"]) == 1
    captured = capsys.readouterr()
    assert "astar           off" in captured.out and "FAILED RUN: ConfigError" in captured.out
    assert "1 failed" in captured.err


def test_eval_movingai_data_folder_gives_the_suites_run_ids(movingai):
    from trenchbot.evaluation.plan import plan_runs
    from trenchbot.evaluation.spec import load_spec
    from trenchbot.plugins.planners.cli import movingai_overrides

    sets = movingai_overrides(data=None, planners=["astar"], params={}, sample=5, seed=0)
    with_data = movingai_overrides(data=movingai, planners=["astar"], params={}, sample=5, seed=0)
    suite = plan_runs(*load_spec("suite:planners-movingai", sets))
    copy = plan_runs(*load_spec("suite:planners-movingai", with_data))
    assert len(suite) == 23 and [(r.point, r.run_id) for r in suite] == [(r.point, r.run_id) for r in copy]


def test_eval_table1_is_the_suite_and_writes_its_table(tmp_path, capsys):
    out = tmp_path / "t1"
    args = ["eval", "table1", "--seeds", "2", "--repeats", "1", "--out", str(out), "-j", "2", "-q"]
    assert main(args) == 0
    captured = capsys.readouterr()
    assert "forward-astar" in captured.out and "11.78" in captured.out  # the paper's figure beside ours
    assert "24 runs planned: 0 already done, 24 finished, 0 failed" in captured.err
    table = json.loads((out / "table1.json").read_text())
    assert len(table["rows"]) == 12 and (table["seeds"], table["repeats"], table["source"]) == (2, 1, "sim")
    for row in table["rows"]:
        assert row["own"]["found"] == row["own"]["runs"] == 2 and row["own"]["failed"] == 0
        assert row["own"]["time_ms_median"] > 0 and row["smoothed"]["inflections"] >= 1
        if row["planner"] == "forward-astar":
            assert row["own"]["corner_cuts"] == 0 and row["own"]["risk"] == "low"
            assert row["smoothed"]["inflections"] == row["own"]["inflections"]
        else:  # the shared smoothing step removes inflection points of the baselines' raw paths
            assert row["smoothed"]["inflections"] <= row["own"]["inflections"]
    sizes = {tuple(s["size_cells"]) for s in table["scenes"]}
    assert len(sizes) == 1 and len({tuple(s["start"]) for s in table["scenes"]}) == 1
    text = (out / "table1.md").read_text()
    assert "2 seeds x 1 timed plans" in text and "dijkstra        3 sim-debris" in text
    summary = (out / "report" / "summary.md").read_text()
    assert "# Suite `table1`" in summary and "runs planned: **24**" in summary
    assert main(args) == 0  # resumed: every run already done, the same table
    assert "24 runs planned: 24 already done, 0 finished" in capsys.readouterr().err
    assert json.loads((out / "table1.json").read_text()) == table


def test_table1_counts_a_failed_run_and_shows_it(tmp_path):
    from trenchbot.evaluation.cli import run_suite
    from trenchbot.plugins.planners.scenes import table1_scenes
    from trenchbot.plugins.planners.table1 import format_table, table_from_sweep

    out = tmp_path / "t1"
    sets = ["seeds.count=1", "axes.planner.values=[dijkstra]", "axes.scene=[1]", "params.scenes=grid",
            "params.repeats=1", 'params.planner_params={"bogus": 1}']
    outcome, _ = run_suite("suite:table1", out=out, engine="inline", overrides=sets, quiet=True, report=False)
    assert outcome.failed == 1
    table = table_from_sweep(out, table1_scenes(0, "grid"), source="grid", seeds=1, repeats=1, scene_seed=0)
    (row,) = table["rows"]
    assert (row["own"]["runs"], row["own"]["finished"], row["own"]["failed"], row["own"]["found"]) == (1, 0, 1, 0)
    assert "0/1 (1 failed)" in format_table(table)


def test_eval_table1_grid_scenes_and_bad_source(tmp_path, capsys):
    out = tmp_path / "grid"
    assert main(["eval", "table1", "--scenes", "grid", "--seeds", "1", "--repeats", "1", "--out", str(out),
                 "-j", "2", "-q"]) == 0
    assert "scenes (grid): L-bend, S-bend, junctions" in capsys.readouterr().out
    assert json.loads((out / "table1.json").read_text())["source"] == "grid"
    assert main(["eval", "table1", "--scenes", "moon", "--out", str(out)]) == 2
    assert "--scenes must be sim or grid" in capsys.readouterr().err


def test_eval_table1_defaults_are_the_suites():
    """Without options the shortcut plans exactly the suite's runs (so they share results)."""
    import typer.main
    from trenchbot.core.cli import build_app
    from trenchbot.evaluation.plan import plan_runs
    from trenchbot.evaluation.spec import load_spec
    from trenchbot.plugins.planners.table1 import suite_overrides

    command = typer.main.get_command(build_app()).commands["eval"].commands["table1"]
    defaults = {p.name: p.default for p in command.params}
    sets = suite_overrides(seeds=defaults["seeds"], repeats=defaults["repeats"], scene_seed=defaults["seed"],
                           source=defaults["scenes"])
    suite = plan_runs(*load_spec("suite:table1"))
    assert [r.run_id for r in plan_runs(*load_spec("suite:table1", sets))] == [r.run_id for r in suite]
