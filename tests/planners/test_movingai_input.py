"""MovingAI maps: exactly ``height`` rows of exactly ``width`` cells, nothing but blank lines after
them (issue 23: extra rows and trailing junk were dropped and the planner ran on a cut map)."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from trenchbot.core.errors import ConfigError
from trenchbot.plugins.planners.movingai import read_map, read_scen


def write_map(path: Path, rows: list[str], *, height: int | None = None, width: int | None = None,
              tail: str = "", newline: str = "\n") -> Path:
    h = len(rows) if height is None else height
    w = len(rows[0]) if width is None else width
    text = newline.join(["type octile", f"height {h}", f"width {w}", "map", *rows]) + newline + tail
    path.write_bytes(text.encode("ascii"))
    return path


ROWS = ["....", ".@@.", "...."]


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_an_exact_map_loads_and_blank_trailing_lines_are_fine(tmp_path: Path, newline: str) -> None:
    grid = read_map(write_map(tmp_path / "a.map", ROWS, tail=newline * 3, newline=newline))
    assert (grid.height, grid.width) == (3, 4) and int(grid.blocked.sum()) == 2


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
@pytest.mark.parametrize(("tail", "line"), [("....\n", 8), ("junk\n", 8), ("\n\n@@@@\n", 10), ("x", 8)])
def test_rows_beyond_the_declared_height_are_an_error_with_the_line_number(tmp_path: Path, tail: str, line: int,
                                                                            newline: str) -> None:
    path = write_map(tmp_path / "b.map", ROWS, newline=newline, tail=tail.replace("\n", newline))
    with pytest.raises(ConfigError, match=rf"b\.map:{line}: .*after the 3 rows the header declares"):
        read_map(path)


def test_a_header_declaring_fewer_rows_than_the_file_has_is_refused(tmp_path: Path) -> None:
    path = write_map(tmp_path / "c.map", ROWS * 3, height=5)
    with pytest.raises(ConfigError, match=r"c\.map:10: 4 lines after the 5 rows"):
        read_map(path)


@pytest.mark.parametrize(("rows", "width", "message"), [
    (["....", "...", "...."], 4, r"d\.map:6: row has 3 cells, header says width 4"),
    (["....", ".....", "...."], 4, r"d\.map:6: row has 5 cells"),
    (["....", "....", "...."], 5, r"d\.map:5: row has 4 cells, header says width 5"),
    (["....", ".... ", "...."], 4, r"d\.map:6: row has 5 cells"),
])
def test_rows_must_have_exactly_width_cells(tmp_path: Path, rows: list[str], width: int, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        read_map(write_map(tmp_path / "d.map", rows, width=width))


def test_a_huge_declared_width_is_refused_before_allocating(tmp_path: Path) -> None:
    path = write_map(tmp_path / "e.map", ["...."], height=1, width=10**12)
    with pytest.raises(ConfigError, match=r"row has 4 cells, header says width 1000000000000"):
        read_map(path)


def test_every_shipped_movingai_map_and_scenario_still_loads(shared_data: Path) -> None:
    maps = sorted((shared_data / "movingai" / "maps").glob("*.map"))
    scens = sorted((shared_data / "movingai" / "scen").glob("*.scen"))
    assert len(maps) >= 10 and len(scens) >= 10
    for path in maps:
        grid = read_map(path)
        assert grid.height > 0 and grid.width > 0
    for path in scens:
        assert read_scen(path)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=300))
def test_random_bytes_after_a_valid_header_give_a_grid_or_a_config_error(data: bytes) -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "f.map"
        path.write_bytes(b"type octile\nheight 3\nwidth 4\nmap\n" + data)
        try:
            grid = read_map(path)
        except ConfigError as exc:
            assert "f.map" in str(exc)
            return
        rows = data.decode("ascii").replace("\r\n", "\n").replace("\r", "\n").split("\n")
        while rows and not rows[-1].strip():
            rows.pop()
        assert grid.blocked.shape == (3, 4)
        assert len(rows) == 3 and all(len(r) == 4 for r in rows)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.text(alphabet=".@TGSW x\t", min_size=0, max_size=6), min_size=0, max_size=8),
       st.integers(1, 6), st.integers(1, 6))
def test_random_maps_load_exactly_or_fail_typed(tmp_path_factory: pytest.TempPathFactory, rows: list[str],
                                                height: int, width: int) -> None:
    path = tmp_path_factory.mktemp("fuzz") / "g.map"
    path.write_text("\n".join(["type octile", f"height {height}", f"width {width}", "map", *rows]) + "\n")
    try:
        grid = read_map(path)
    except ConfigError:
        stripped = list(rows)
        while stripped and not stripped[-1].strip():
            stripped.pop()
        assert len(stripped) != height or any(len(r) != width or set(r) - set(".@TGSW") for r in stripped)
        return
    assert grid.blocked.shape == (height, width)
    kept = rows[:height]
    assert all(len(r) == width for r in kept)
    assert all(not r.strip() for r in rows[height:])
