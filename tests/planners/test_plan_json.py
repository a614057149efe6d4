"""``trenchbot plan --out`` is strict JSON with self-consistent lengths (issue 23).

Every line is parsed with a strict parser (``NaN``/``Infinity`` refused), and an independent
checker recomputes, from the file alone, ``grid_length`` from ``path`` (octile) and ``length`` from
``waypoints`` (polyline), checks that ``path`` is a legal 8-connected chain on the map and that the
waypoints run from the start to the goal along it.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from trenchbot.core.cli import main
from trenchbot.core.jsonout import dumps, jsonable, loads_strict
from trenchbot.plugins.planners.movingai import read_map
from trenchbot.plugins.planners.scenarios import Summary


def strict_lines(path: Path) -> list[dict]:
    return [loads_strict(line) for line in path.read_text().splitlines() if line.strip()]


def octile(cells: list[list[int]]) -> float:
    total = 0.0
    for (x0, y0), (x1, y1) in itertools.pairwise(cells):
        dx, dy = abs(x1 - x0), abs(y1 - y0)
        assert max(dx, dy) == 1, "path steps must go to an 8-neighbour"
        total += math.sqrt(2.0) if dx and dy else 1.0
    return total


def polyline(points: list[list[int]]) -> float:
    return sum(math.hypot(x1 - x0, y1 - y0) for (x0, y0), (x1, y1) in itertools.pairwise(points))


def check_record(rec: dict, blocked: np.ndarray) -> None:
    assert rec["found"], rec
    path, waypoints = rec["path"], rec["waypoints"]
    assert path[0] == rec["start"] and path[-1] == rec["goal"]
    assert waypoints[0] == rec["start"] and waypoints[-1] == rec["goal"]
    assert all(not blocked[y, x] for x, y in path)
    assert rec["grid_length"] == pytest.approx(octile(path), rel=1e-9, abs=1e-9)
    assert rec["length"] == pytest.approx(polyline(waypoints), rel=1e-9, abs=1e-9)
    on_path = {tuple(c) for c in path}
    assert all(tuple(w) in on_path for w in waypoints), "waypoints are cells of the path"
    assert rec["length"] <= rec["grid_length"] + 1e-9  # straightening never lengthens the chain
    clearance = rec["min_clearance"]
    assert clearance is None or math.isfinite(clearance)


@pytest.mark.parametrize("planner", ["forward-astar", "astar", "improved-astar"])
@pytest.mark.parametrize(("map_name", "scen_name"), [("random-32-32-20", "random-32-32-20-random-1"),
                                                     ("empty-32-32", "empty-32-32-even-1"),
                                                     ("room-32-32-4", "room-32-32-4-even-1")])
def test_plan_out_is_strict_json_and_its_lengths_check_out(shared_data: Path, tmp_path: Path, planner: str,
                                                           map_name: str, scen_name: str) -> None:
    d = shared_data / "movingai"
    out = tmp_path / "plan.jsonl"
    code = main(["plan", str(d / "maps" / f"{map_name}.map"), "--scen", str(d / "scen" / f"{scen_name}.scen"),
                 "--planner", planner, "--limit", "60", "--out", str(out)])
    assert code in (0, 1)
    text = out.read_text()
    assert "Infinity" not in text and "NaN" not in text
    records = strict_lines(out)
    assert len(records) == 60
    blocked = read_map(d / "maps" / f"{map_name}.map").blocked
    for rec in records:
        if planner == "improved-astar" and not rec["legal"]:
            continue  # it may cut corners; the lengths are still checked below
        check_record(rec, blocked)
    for rec in records:
        assert rec["length"] == pytest.approx(polyline(rec["waypoints"]), abs=1e-9)
    if planner == "astar":
        assert all(r["length"] == pytest.approx(r["grid_length"]) for r in records)
        assert all(r["length"] == pytest.approx(r["optimal"], rel=1e-5) for r in records)


def test_forward_astar_on_the_issue_query_gives_waypoints_that_explain_its_length(shared_data: Path,
                                                                                 tmp_path: Path) -> None:
    d = shared_data / "movingai"
    out = tmp_path / "q.jsonl"
    main(["plan", str(d / "maps" / "random-64-64-10.map"), "--scen", str(d / "scen" / "random-64-64-10-random-1.scen"),
          "--planner", "forward-astar", "--limit", "40", "--out", str(out)])
    records = strict_lines(out)
    straightened = [r for r in records if r["found"] and r["length"] < r["grid_length"] - 1e-6]
    assert straightened, "forward A* straightens some paths on this map"
    for rec in straightened:
        assert len(rec["waypoints"]) < len(rec["path"])
        assert rec["length"] == pytest.approx(polyline(rec["waypoints"]))


def test_plan_json_summary_is_strict_even_with_nothing_found() -> None:
    summary = Summary("x.scen", "astar")
    summary.add({"query": 0, "found": False, "time_ms": 0.1, "reason": "start blocked"})
    data = summary.as_dict()
    assert math.isnan(data["length_ratio_mean"])
    parsed = loads_strict(dumps(data))
    assert parsed["length_ratio_mean"] is None and parsed["length_ratio_max"] is None


def test_jsonout_maps_non_finite_values_to_null_and_numpy_to_python() -> None:
    value = {"a": float("inf"), "b": [float("nan"), -float("inf"), 1.5], "c": np.float32(2.5), "d": np.int64(3),
             "e": np.array([1.0, np.inf]), "f": (np.bool_(True), None), 4: "key"}
    text = dumps(value, indent=1)
    assert loads_strict(text) == {"a": None, "b": [None, None, 1.5], "c": 2.5, "d": 3, "e": [1.0, None],
                                  "f": [True, None], "4": "key"}
    assert jsonable(float("nan")) is None
    with pytest.raises(ValueError, match="NaN"):
        loads_strict('{"x": NaN}')
    with pytest.raises(ValueError, match="Infinity"):
        loads_strict(json.dumps({"x": float("inf")}))
    assert loads_strict(dumps(object(), default=lambda o: float("inf"))) is None
    with pytest.raises(TypeError):
        dumps(object())
