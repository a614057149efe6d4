"""``trenchbot report`` on damaged mission records: a report of what was readable, or a clear error.

A real record comes from a short loopback inspection mission (every line type, frames, map). It is
damaged the ways a disk, a kill or a careless copy damage files (truncated, bytes flipped, lines of
garbage, files deleted or replaced, an empty folder) and reported: exit status 0 with one warning per
problem naming the file and line (and the problems listed in the HTML) while something is usable, 2
with a one-line error when nothing is; never a traceback, never a hang, bounded memory. The record
line parser and the reader are fuzzed with hypothesis (bytes, mutations, well-formed lines with
wrong field values).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import tracemalloc
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from trenchbot.core.cli import main as cli_main
from trenchbot.core.errors import LogFormatError
from trenchbot.plugins.inspection.alarms import summary_alarms
from trenchbot.plugins.inspection.record import (
    MAX_LINE_BYTES,
    MissionRecord,
    check_line,
    parse_line,
    read_record,
)
from trenchbot.plugins.inspection.report import record_grades, write_report

pytestmark = pytest.mark.timeout(300)

RECORD = Path("inspection") / "record.jsonl"
ENV = {"gas": [["CH4", 7.0, 14.0, 0.8]], "hot_spots": [[3.0, 30.0, 0.5]], "humidity": 91.0}
MISSION = {"length_m": 6.0, "checkpoint_every_m": 3.0, "checkpoint_sample_s": 1.0, "hold_timeout_s": 5.0}


@pytest.fixture(scope="module")
def real_run(run_mission: Callable[..., object], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished loopback inspection run: record with every line type, frames, map, summary.json."""
    out = tmp_path_factory.mktemp("fuzz-report") / "run"
    run_mission(out, ENV, MISSION, duration=40.0)
    kinds = {json.loads(line)["type"] for line in (out / RECORD).read_text().splitlines()}
    assert {"meta", "reading", "alarm", "state", "checkpoint", "frame", "pose", "end"} <= kinds
    assert (out / "inspection" / "map.npz").is_file()
    return out


@pytest.fixture(scope="module")
def small_run(real_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The real run with every 12th reading and pose line (fast reports); all other lines kept."""
    out = tmp_path_factory.mktemp("fuzz-report-small") / "run"
    shutil.copytree(real_run, out, ignore=shutil.ignore_patterns("report*", "*.rrd"))
    lines = (real_run / RECORD).read_text().splitlines()
    kept = [line for k, line in enumerate(lines)
            if k % 12 == 0 or json.loads(line)["type"] not in ("reading", "pose")]
    (out / RECORD).write_text("\n".join(kept) + "\n")
    return out


def copy_run(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("report*", "*.rrd"))
    return dst


# --------------------------------------------------------------------------- damage kinds, end to end


def _flip(path: Path, positions: list[int]) -> None:
    data = bytearray(path.read_bytes())
    for p in positions:
        data[p % len(data)] ^= 0x5A
    path.write_bytes(bytes(data))


def _lines(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8").splitlines()


def _insert_garbage(d: Path) -> None:
    lines = _lines(d / RECORD)
    lines[5:5] = ["garbage{", '{"type": "reading", "t": 3}', '{"type": "pose", "t": "x", "x": 0, "y": 0}',
                  "[" * 100_000, '{"type": "reading", "t": 1, "quantity": "ch4", "value": "a"}']
    (d / RECORD).write_text("\n".join(lines) + "\n")


def _truncate(d: Path) -> None:
    p = d / RECORD
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2 + 7])


def _damage_meta(d: Path) -> None:
    lines = _lines(d / RECORD)
    meta = json.loads(lines[0])
    meta["rules"]["ch4"]["thresholds"] = "x"
    meta["grading"] = 5
    meta["route"] = "abc"
    lines[0] = json.dumps(meta)
    (d / RECORD).write_text("\n".join(lines) + "\n")


def _tear_meta(d: Path) -> None:
    p = d / RECORD
    data = bytearray(p.read_bytes())
    data[data.index(b'"rules":') + 7] = ord(";")  # one byte of the meta line
    p.write_bytes(bytes(data))


def _corrupt_frames(d: Path) -> None:
    for f in sorted((d / "inspection" / "frames").iterdir())[:2]:
        f.write_bytes(f.read_bytes()[:40])


def _cut_map(d: Path) -> None:
    p = d / "inspection" / "map.npz"
    p.write_bytes(p.read_bytes()[:300])


# name -> (damage, exit status, what stderr says, what the HTML's problem list says)
DAMAGE: dict[str, tuple[Callable[[Path], None], int, list[str], list[str]]] = {
    "truncated record": (_truncate, 0, ["record.jsonl: the last line is torn"], ["last line is torn"]),
    "garbage lines": (_insert_garbage, 0, ["skipped 5 of", "record.jsonl line 6: not JSON",
                                           "line 7: reading line without 'quantity'",
                                           "line 8: pose line: 't' is 'x', not a finite number",
                                           "line 9: nested too deeply",
                                           "line 10: reading line: 'value' is 'a', not a finite number"],
                      ["record.jsonl line 9: nested too deeply"]),
    "meta fields damaged": (_damage_meta, 0, ["alarm rule 'ch4' is invalid and left out (rules.ch4.thresholds",
                                              "grading is invalid, the defaults are used",
                                              "route 'abc' is not a list of [x, y] points"], ["alarm rule"]),
    "meta line torn": (_tear_meta, 0, ["record.jsonl line 1: the meta line is unreadable",
                                       "the default alarm thresholds are used"], ["meta line is unreadable"]),
    "frames cut short": (_corrupt_frames, 0, ["frame frames/00001-ir.png: not a whole PNG file"],
                         ["00002-hd.png: not a whole PNG"]),
    "frames deleted": (lambda d: shutil.rmtree(d / "inspection" / "frames"), 0,
                       ["frame frames/00001-ir.png: missing"], ["missing; not shown"]),
    "map cut short": (_cut_map, 0, ["map.npz: not a readable npz file"], ["map.npz"]),
    "map deleted": (lambda d: (d / "inspection" / "map.npz").unlink(), 0, [], []),
    "profile.yaml deleted": (lambda d: (d / "profile.yaml").unlink(), 0, [], []),
    "summary.json garbage": (lambda d: (d / "summary.json").write_bytes(b'{"navigation": 5, \xff'), 0,
                             ["summary.json: unreadable (not UTF-8 text at byte 18)"], ["summary.json"]),
    "summary.json a list": (lambda d: (d / "summary.json").write_text("[1, 2]"), 0,
                            ["summary.json: a JSON list, not an object"], []),
    "record emptied": (lambda d: (d / RECORD).write_bytes(b""), 2, ["record.jsonl: the record is empty (0 bytes)"],
                       []),
    "record binary": (lambda d: (d / RECORD).write_bytes(bytes(range(256)) * 40), 2,
                      ["record.jsonl: no readable line in 10240 bytes (line 1: not JSON at column 1"], []),
    "record deleted": (lambda d: (d / RECORD).unlink(), 2, ["no mission record (expected inspection/record.jsonl"],
                       []),
    "record a folder": (lambda d: ((d / RECORD).unlink(), (d / RECORD).mkdir()), 2,
                        ["record.jsonl: not a regular file"], []),
    "meta line deleted": (lambda d: (d / RECORD).write_text("\n".join(_lines(d / RECORD)[1:]) + "\n"), 2,
                          ["record.jsonl: line 1 is a", "not the record's meta line"], []),
    "empty folder": (lambda d: (shutil.rmtree(d), d.mkdir()), 2, ["no mission record"], []),
}


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_report_on_a_damaged_record_names_the_damage(kind: str, small_run: Path, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    damage, status, said, listed = DAMAGE[kind]
    run = copy_run(small_run, tmp_path / "run")
    damage(run)
    code = cli_main(["report", str(run)])
    err = capsys.readouterr().err
    assert code == status, err
    for text in said:
        assert text in err, f"{text!r} not in {err!r}"
    if status == 0:
        html = (run / "report.html").read_text()
        assert ("Damaged record." in html) == bool(said)
        for text in listed:
            assert text.replace("'", "&#x27;") in html
        assert "id='readings'" in html and "id='thresholds'" in html
    else:
        assert not (run / "report.html").exists()
        assert err.count("\n") <= 2  # one line, no traceback


def test_the_cli_prints_no_traceback_and_keeps_its_exit_statuses(small_run: Path, tmp_path: Path) -> None:
    damaged = copy_run(small_run, tmp_path / "damaged")
    _insert_garbage(damaged)
    _corrupt_frames(damaged)
    empty = tmp_path / "empty"
    empty.mkdir()
    for folder, status in ((damaged, 0), (empty, 2)):
        done = subprocess.run([sys.executable, "-m", "trenchbot.core.cli", "report", str(folder)],
                              capture_output=True, text=True, timeout=240)
        assert done.returncode == status, done.stderr
        assert "Traceback" not in done.stderr
    assert (damaged / "report.html").is_file()


def test_the_first_lines_are_listed_and_the_rest_counted(small_run: Path, tmp_path: Path) -> None:
    run = copy_run(small_run, tmp_path / "run")
    lines = _lines(run / RECORD)
    (run / RECORD).write_text("\n".join([lines[0], *(["{oops"] * 45), *lines[1:]]) + "\n")
    record = read_record(run)
    problems = record.problems()
    assert problems[0] == f"record.jsonl: skipped 45 of {len(lines) + 45} lines"
    assert problems[1].startswith("record.jsonl line 2: not JSON") and "line 21:" in problems[20]
    assert problems[21] == "record.jsonl: 25 more unreadable lines"
    assert len(record.readings) == sum('"type":"reading"' in line for line in lines)


def test_a_frame_path_outside_the_record_is_never_embedded(small_run: Path, tmp_path: Path) -> None:
    run = copy_run(small_run, tmp_path / "run")
    secret = tmp_path / "secret.png"
    secret.write_bytes(b"\x89PNG\r\n\x1a\n" + b"SECRET-BYTES" * 10 + b"IEND\xaeB`\x82")
    lines = _lines(run / RECORD)
    lines[2:2] = [json.dumps({"type": "frame", "t": 1.0, "kind": "ir", "file": "../../secret.png"}),
                  json.dumps({"type": "frame", "t": 1.0, "kind": "ir", "file": str(secret)})]
    (run / RECORD).write_text("\n".join(lines) + "\n")
    (run / "inspection" / "frames" / "escape.png").symlink_to(secret)
    lines.insert(2, json.dumps({"type": "frame", "t": 1.0, "kind": "ir", "file": "frames/escape.png"}))
    (run / RECORD).write_text("\n".join(lines) + "\n")
    record = read_record(run)
    assert [record.line_problems[n] for n in record.bad_lines] == [
        "frame line: file '../../secret.png' is not a path inside the record folder",
        f"frame line: file {str(secret)!r} is not a path inside the record folder"]
    html = write_report(run, record=record).read_text()
    assert "SECRET" not in html and b"SECRET" not in b"".join(
        p.read_bytes() for p in (run / "report").iterdir())
    import base64

    assert base64.b64encode(secret.read_bytes())[:40].decode() not in html
    assert "frame frames/escape.png: outside the record folder; not shown" in record.warnings


def _npz_with_shape(path: Path, shape: tuple[int, ...]) -> None:
    """A map.npz whose data array claims ``shape`` but holds 16 bytes (a damaged header)."""
    with zipfile.ZipFile(path, "w") as zf:
        header = {"descr": "|i1", "fortran_order": False, "shape": shape}
        import io

        buf = io.BytesIO()
        np.lib.format.write_array_header_1_0(buf, header)
        zf.writestr("data.npy", buf.getvalue() + bytes(16))
        for name, arr in (("resolution", np.float64(0.1)), ("origin", np.zeros(3))):
            b = io.BytesIO()
            np.save(b, arr)
            zf.writestr(f"{name}.npy", b.getvalue())


@pytest.mark.parametrize("shape", [(200_000, 200_000), (4, 4), (1 << 40,)])
def test_a_map_with_a_damaged_shape_allocates_nothing(small_run: Path, tmp_path: Path, shape: tuple[int, ...]) -> None:
    run = copy_run(small_run, tmp_path / "run")
    _npz_with_shape(run / "inspection" / "map.npz", shape)
    record = read_record(run)
    tracemalloc.start()
    try:
        grid = record.map()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    if shape == (4, 4):
        assert grid is not None and grid.data.shape == (4, 4)
        return
    assert grid is None and peak < 5_000_000
    assert any(w.startswith("map.npz: array 'data' claims shape") for w in record.warnings)


def test_a_damaged_segment_length_or_far_chainage_does_not_grade_forever(small_run: Path, tmp_path: Path) -> None:
    run = copy_run(small_run, tmp_path / "run")
    lines = _lines(run / RECORD)
    meta = json.loads(lines[0])
    meta["grading"] = {"segment_m": 1e-12}
    lines[0] = json.dumps(meta)
    lines.insert(1, json.dumps({"type": "reading", "t": 0.5, "quantity": "ch4", "value": 1.0, "chainage_m": 1e300}))
    (run / RECORD).write_text("\n".join(lines) + "\n")
    record = read_record(run)
    assert record.line_problems[2] == "reading line: 'chainage_m' is 1e+300, not a number within +-1e+06 m"
    grades = record_grades(record)
    assert 0 < len(grades) < 100
    assert any("segment_m 1e-12 would make over 100000 segments" in w for w in record.warnings)


# --------------------------------------------------------------------------- hypothesis: the line parser

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                        HealthCheck.function_scoped_fixture])
LINE_TYPES = ["meta", "reading", "alarm", "state", "checkpoint", "frame", "pose", "end", "other"]
json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=6,
)
FIELDS = ["t", "quantity", "value", "x", "y", "chainage_m", "rule", "change", "level", "action", "time_s", "to",
          "from", "kind", "file", "label", "max_c", "yaw", "state", "summary", "route", "rules", "grading"]


@FUZZ
@given(data=st.binary(max_size=400))
@example(data=b"[" * 100_000)  # RecursionError from json: was a traceback
@example(data=b'{"type": "reading", "t": 1, "quantity": "ch4", "value": "a"}')  # TypeError in grading
@example(data=b'{"type": "frame", "t": 1, "kind": "ir", "file": "../../etc/passwd"}')  # read outside the folder
@example(data=b'{"type": "pose", "t": 1e400, "x": 0, "y": 0}')  # t = inf
@example(data=b'{"type": "reading", "t": 1, "quantity": "o2", "chainage_m": 1e300}')  # endless grading
@example(data=b"\xff\xfe{}")
def test_parse_line_never_raises(data: bytes) -> None:
    obj, problem, _kind = parse_line(data)
    assert (obj is None) != (problem is None)
    if obj is not None:
        assert check_line(obj) is None and isinstance(obj["t"], int | float)
    else:
        assert isinstance(problem, str) and problem and "\n" not in problem


def test_a_line_longer_than_the_limit_is_not_parsed() -> None:
    obj, problem, _ = parse_line(b'{"type": "reading", "t": 1, "quantity": "' + b"x" * MAX_LINE_BYTES + b'"}')
    assert obj is None and problem is not None and "over" in problem


def _lines_strategy() -> st.SearchStrategy[list[dict[str, object]]]:
    line = st.fixed_dictionaries(
        {"type": st.sampled_from(LINE_TYPES), "t": st.one_of(st.floats(0, 100), json_values)},
        optional={f: json_values | st.floats(-50, 50) | st.sampled_from(["ch4", "raised", "warning", "ir", "note"])
                  for f in FIELDS if f != "t"},
    )
    return st.lists(line, max_size=25)


def _check_usable(record: MissionRecord) -> None:
    """What the report reads from a record must be there with the right types."""
    for lst in (record.readings, record.alarms, record.states, record.frames, record.poses, record.checkpoints):
        for item in lst:
            assert check_line(item) is None
    _ = record.last_time, record.problems(), record.route(), record.rules()
    summary_alarms(record.alarms)
    for grade in record_grades(record):
        assert grade["grade"] in "ABCD"


@settings(FUZZ, max_examples=80)
@given(lines=_lines_strategy())
@example(lines=[{"type": "alarm", "t": 1.0, "rule": "ch4", "quantity": "ch4", "change": "raised", "action": "note",
                 "time_s": 1.0}])  # no level / value: KeyError in summary_alarms
@example(lines=[{"type": "alarm", "t": 1.0, "rule": "ch4", "quantity": "ch4", "change": "raised", "level": "warning",
                 "action": "note", "value": 1.0, "time_s": 1.0, "x": 2.0}])  # x without y: plotting failed
def test_well_formed_lines_with_wrong_values_are_skipped_or_usable(small_run: Path,
                                                                   lines: list[dict[str, object]]) -> None:
    meta = _lines(small_run / RECORD)[0]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        text = meta + "\n" + "\n".join(json.dumps(line, allow_nan=True) for line in lines) + "\n"
        (folder / "record.jsonl").write_text(text)
        record = read_record(folder)
        assert record.lines_read + len(record.bad_lines) == len(lines) + 1
        _check_usable(record)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(cut=st.integers(0, 1 << 30), flips=st.lists(st.tuples(st.integers(0, 1 << 30), st.integers(1, 255)),
                                                   max_size=6),
       garbage=st.lists(st.tuples(st.integers(0, 1 << 30), st.binary(max_size=40)), max_size=3))
@example(cut=0, flips=[], garbage=[])
@example(cut=1 << 30, flips=[(3, 1)], garbage=[])  # the meta line unreadable: was "not a mission record"
def test_a_mutated_real_record_reads_or_fails_cleanly(real_run: Path, cut: int, flips: list[tuple[int, int]],
                                                      garbage: list[tuple[int, bytes]]) -> None:
    data = bytearray((real_run / RECORD).read_bytes())
    data = data[: cut % (len(data) + 1)]
    for pos, value in flips:
        if data:
            data[pos % len(data)] ^= value
    for pos, blob in garbage:
        at = pos % (len(data) + 1)
        data[at:at] = blob
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "record.jsonl").write_bytes(bytes(data))
        try:
            record = read_record(folder)
        except LogFormatError as exc:
            assert "record.jsonl" in str(exc) and "\n" not in str(exc)
            return
        _check_usable(record)
        assert record.lines_read >= 1


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                HealthCheck.function_scoped_fixture])
@given(lines=_lines_strategy(), seed=st.integers(0, 2**16))
def test_the_report_renders_from_any_readable_damage(small_run: Path, lines: list[dict[str, object]],
                                                     seed: int) -> None:
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as tmp:
        run = copy_run(small_run, Path(tmp) / "run")
        original = _lines(run / RECORD)
        keep = [original[0]] + [line for line in original[1:] if rng.random() < 0.5]
        mixed = keep + [json.dumps(line, allow_nan=True) for line in lines]
        order = [0, *(1 + rng.permutation(len(mixed) - 1))]
        (run / RECORD).write_text("\n".join(mixed[i] for i in order) + "\n")
        path = write_report(run)
        assert "id='summary'" in path.read_text()
