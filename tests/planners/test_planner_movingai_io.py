"""MovingAI .map/.scen reading: real files, CRLF, and malformed input as typed errors."""

from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from trenchbot.core.errors import ConfigError
from trenchbot.plugins.planners.movingai import read_map, read_scen

MAP = "type octile\nheight 3\nwidth 4\nmap\n..@.\n.TG.\nWS.O\n"
SCEN = "version 1\n0\tx.map\t4\t3\t0\t0\t3\t0\t3.41421356\n1\tx.map\t4\t3\t1\t0\t1\t0\t0\n"


def test_real_map_and_scen(movingai):
    grid = read_map(movingai / "maps" / "arena.map")
    assert grid.blocked.shape == (49, 49)
    assert grid.blocked[0].all()  # the border row is trees
    queries = read_scen(movingai / "scen" / "arena.map.scen")
    assert len(queries) == 160
    q = queries[0]
    assert (q.width, q.height) == (49, 49)
    assert not grid.blocked[q.start_cell] and not grid.blocked[q.goal_cell]
    assert q.start_cell == (q.start[1], q.start[0])


def test_terrain_codes_and_crlf(tmp_path):
    for name, text in (("lf.map", MAP), ("crlf.map", MAP.replace("\n", "\r\n"))):
        path = tmp_path / name
        path.write_bytes(text.encode())
        blocked = read_map(path).blocked
        expected = np.array([[0, 0, 1, 0], [0, 1, 0, 0], [1, 0, 0, 1]], dtype=bool)
        np.testing.assert_array_equal(blocked, expected)
    scen = tmp_path / "x.scen"
    scen.write_bytes(SCEN.replace("\n", "\r\n").encode())
    queries = read_scen(scen)
    assert [q.goal for q in queries] == [(3, 0), (1, 0)]
    assert math.isclose(queries[0].optimal, 3.41421356)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("type octile\nheight 3\nwidth 4\n", "no .map. line"),
        ("type octile\nheight 3\nwidth 4\n..@.\n", ":4: unexpected header line"),
        ("type octile\nheight x\nwidth 4\nmap\n....\n", "height must be a positive integer"),
        ("type octile\nwidth 4\nmap\n....\n", "no 'height'"),
        ("type octile\nheight 2\nwidth 4\nmap\n....\n", "header says 2"),
        ("type octile\nheight 2\nwidth 4\nmap\n....\n...\n", ":6: row has 3 cells"),
        ("type octile\nheight 1\nwidth 4\nmap\n..x.\n", "unknown terrain 'x' at column 2"),
        ("type hex\nheight 1\nwidth 1\nmap\n.\n", "only 'type octile'"),
        ("type octile\nheight 1\nwidth 1\nbogus 3\nmap\n.\n", "unexpected header line"),
    ],
)
def test_malformed_map(tmp_path, text, needle):
    path = tmp_path / "bad.map"
    path.write_text(text)
    with pytest.raises(ConfigError, match=needle) as info:
        read_map(path)
    assert "bad.map" in str(info.value)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("version 1\n0\tx.map\t4\t3\t0\t0\t3\n", ":2: expected 9 fields"),
        ("version 1\n0\tx.map\t4\t3\t0\tA\t3\t0\t3.0\n", ":2: non-numeric"),
        ("version 1\n0\tx.map\t4\t3\t0\t0\t3\t0\tnan\n", "bad size"),
        ("version 1\n0\tx.map\t0\t3\t0\t0\t3\t0\t1\n", "bad size"),
    ],
)
def test_malformed_scen(tmp_path, text, needle):
    path = tmp_path / "bad.scen"
    path.write_text(text)
    with pytest.raises(ConfigError, match=needle):
        read_scen(path)


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        read_map(tmp_path / "absent.map")
    path = tmp_path / "bin.scen"
    path.write_bytes(b"version 1\n\xff\xfe")
    with pytest.raises(ConfigError, match="non-ASCII byte 0xff"):
        read_scen(path)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=200) | st.text(alphabet=".@TGSOW\n\r\t 0123456789abcdeimnoprtvwxyh", max_size=200))
def test_fuzz_readers_raise_only_config_errors(tmp_path, data):
    raw = data.encode() if isinstance(data, str) else data
    for name, reader in (("f.map", read_map), ("f.scen", read_scen)):
        path = tmp_path / name
        path.write_bytes(raw)
        with contextlib.suppress(ConfigError):
            reader(path)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rows=st.lists(st.text(alphabet=".@T", min_size=5, max_size=5), min_size=1, max_size=6), crlf=st.booleans())
def test_fuzz_valid_maps_round_trip(tmp_path, rows, crlf):
    text = f"type octile\nheight {len(rows)}\nwidth 5\nmap\n" + "\n".join(rows) + "\n"
    if crlf:
        text = text.replace("\n", "\r\n")
    path = tmp_path / "ok.map"
    path.write_bytes(text.encode())
    blocked = read_map(path).blocked
    assert blocked.tolist() == [[ch != "." for ch in row] for row in rows]
