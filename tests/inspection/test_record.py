"""The mission record survives a crash: flushed lines, torn last line, SIGKILL mid-mission."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from trenchbot.core.cli import main as cli_main
from trenchbot.core.errors import LogFormatError
from trenchbot.core.messages import OccupancyGrid, Pose2D
from trenchbot.plugins.inspection.record import RecordWriter, read_record

HERE = Path(__file__).parent


def test_lines_are_readable_while_the_writer_is_still_open(tmp_path: Path) -> None:
    writer = RecordWriter(tmp_path / "inspection", fsync_every_s=0)
    writer.write("meta", 0.0, profile="p")
    writer.write("reading", 1.0, quantity="ch4", value=float("nan"), chainage_m=np.float64(2.5))
    writer.write("state", 1.5, **{"from": "idle", "to": "driving"})
    rec = read_record(tmp_path)  # no close(): what a killed process leaves
    assert rec.meta["profile"] == "p" and not rec.complete
    assert rec.readings == [{"type": "reading", "t": 1.0, "quantity": "ch4", "value": None, "chainage_m": 2.5}]
    assert rec.states[0]["to"] == "driving"
    writer.save_map(OccupancyGrid(0.1, Pose2D(-1.0, -2.0), np.full((4, 6), 100, dtype=np.int8)))
    name = writer.save_frame(2.0, "ir", np.zeros((4, 5, 3), dtype=np.uint8), label="cp")
    grid = read_record(tmp_path).map()
    assert grid is not None and grid.data.shape == (4, 6) and grid.origin.x == -1.0
    assert (tmp_path / "inspection" / "frames" / name).is_file()
    writer.close()
    writer.write("reading", 3.0, quantity="co", value=1.0)  # after close: ignored, no error


def test_a_torn_last_line_is_dropped_and_flagged(tmp_path: Path) -> None:
    folder = tmp_path / "inspection"
    folder.mkdir()
    lines = [json.dumps({"type": "meta", "t": 0}), json.dumps({"type": "reading", "t": 1, "quantity": "o2",
                                                                 "value": 20.9, "chainage_m": 0.0})]
    (folder / "record.jsonl").write_text("\n".join(lines) + '\n{"type": "reading", "t": 2, "quan')
    rec = read_record(tmp_path)
    assert rec.torn_last_line and not rec.bad_lines and len(rec.readings) == 1


def test_a_bad_line_in_the_middle_is_skipped_and_listed(tmp_path: Path) -> None:
    folder = tmp_path / "inspection"
    folder.mkdir()
    (folder / "record.jsonl").write_text('{"type": "meta", "t": 0}\n\x00garbage\n[1, 2]\n{"type": "end", "t": 5}\n')
    rec = read_record(tmp_path)
    assert rec.bad_lines == [2, 3] and rec.complete and not rec.torn_last_line


def test_missing_or_foreign_records_are_log_format_errors(tmp_path: Path) -> None:
    with pytest.raises(LogFormatError, match="no mission record"):
        read_record(tmp_path)
    (tmp_path / "record.jsonl").write_text('{"type": "reading", "t": 0}\n')
    with pytest.raises(LogFormatError, match="meta line"):
        read_record(tmp_path)
    assert cli_main(["report", str(tmp_path / "nope")]) == 2
    (tmp_path / "record.jsonl").unlink()
    assert cli_main(["report", str(tmp_path)]) == 2


KILL_SCRIPT = """
import sys
sys.path.insert(0, {here!r})
from pathlib import Path
from inspection_support import run_inspection
env = {{"gas": [["CH4", 5.0, 14.0, 0.8]], "hot_spots": [[3.0, 30.0, 0.5]]}}
mission = {{"length_m": 400.0, "checkpoint_every_m": 2.0, "checkpoint_sample_s": 1.0, "hold_timeout_s": 5.0,
            "on_hold_timeout": "continue"}}
run_inspection(Path({out!r}), env, mission, duration=4000.0)
"""


def test_a_killed_run_leaves_a_record_that_gives_a_partial_report(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT.format(here=str(HERE), out=str(out))],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    record_file = out / "inspection" / "record.jsonl"
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline:
            if record_file.is_file() and record_file.read_text().count('"to":"at_checkpoint"') >= 3:
                break
            if proc.poll() is not None:
                pytest.fail(f"the run ended by itself: {proc.stderr.read().decode()[-2000:]}")
            time.sleep(0.05)
        else:
            pytest.fail("the record never showed three checkpoints")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    rec = read_record(out)
    assert not rec.complete and rec.meta["profile"] == "inspection-test"
    assert sum(s["to"] == "at_checkpoint" for s in rec.states) >= 3
    assert any(a["rule"] == "ch4" and a["change"] == "raised" for a in rec.alarms)
    assert not (out / "summary.json").exists()  # the run never got to write it
    assert cli_main(["report", str(out)]) == 0
    html = (out / "report.html").read_text()
    assert "Partial report" in html and "ch4" in html and "alarm_hold" in html
    for png in ("route_map.png", "readings.png", "grades.png", "navigation.png"):
        assert (out / "report" / png).stat().st_size > 1000
