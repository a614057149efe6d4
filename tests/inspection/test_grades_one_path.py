"""summary.json and report.html grade a run through one code path (issue 23: the report also
counted the IR hot-spot readings tagged ``far`` and graded 0-5 m C 0.69 where the summary said A 0.0)."""

from __future__ import annotations

import html
import json
import re
from pathlib import Path

import pytest
from trenchbot.plugins.inspection.assessment import Reading, compute_grades, grade_segments, graded_reading

WORLD = Path(__file__).resolve().parents[2] / "sim" / "worlds" / "inspection-30.yaml"


@pytest.mark.parametrize(("fields", "counts"), [
    ({"quantity": "ch4", "value": 3.0, "chainage_m": 2.0}, True),
    ({"quantity": "ir_hotspot", "value": 9.0, "chainage_m": 2.0, "far": True}, False),
    ({"quantity": "ir_hotspot", "value": 9.0, "chainage_m": 2.0, "graded": False}, False),
    ({"quantity": "ir_hotspot", "value": 9.0, "chainage_m": 2.0, "located": "floor", "fixes": 3}, True),
    ({"quantity": "co", "value": None, "chainage_m": 2.0}, False),
    ({"quantity": "co", "value": float("nan"), "chainage_m": 2.0}, False),
    ({"quantity": "co", "value": 1.0, "chainage_m": None}, False),
    ({"quantity": "co", "value": 1.0, "chainage_m": float("inf")}, False),
    ({"quantity": "co", "value": "x", "chainage_m": 1.0}, False),
    ({"quantity": "co", "value": True, "chainage_m": 1.0}, False),
    ({"value": 1.0, "chainage_m": 1.0}, False),
])
def test_which_readings_count(fields: dict, counts: bool) -> None:
    reading = graded_reading(fields)
    assert (reading is not None) == counts
    if reading is not None:
        assert reading == Reading(fields["quantity"], float(fields["value"]), float(fields["chainage_m"]))


def test_compute_grades_is_grade_segments_as_dicts() -> None:
    readings = [Reading("ch4", 12.0, 1.0), Reading("temperature", 20.0, 7.0), Reading("co", 60.0, 12.5)]
    assert compute_grades(readings) == [g.as_dict() for g in grade_segments(readings)]


@pytest.fixture(scope="module")
def short_bench(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from trenchbot.core.profile import load_profile
    from trenchbot.core.runtime import Runtime

    out = tmp_path_factory.mktemp("bench60")
    profile = load_profile("bench", [f"devices.sim.params.world={WORLD}", "observers.view.params.serve=false",
                                     "mission.duration_s=60"])
    runtime = Runtime(profile, output_dir=out)
    runtime.run()
    assert runtime.summary.status == "completed", runtime.summary.error
    return out


@pytest.mark.slow
def test_summary_and_report_grade_the_same_run_alike(short_bench: Path) -> None:
    from trenchbot.core.cli import main
    from trenchbot.plugins.inspection.record import read_record
    from trenchbot.plugins.inspection.report import record_grades

    summary = json.loads((short_bench / "summary.json").read_text())["grades"]
    record = read_record(short_bench / "inspection")
    assert summary and record_grades(record) == summary
    # the run has readings that do not count (IR hot spots seen too far away to place), so a report
    # that graded every reading would disagree: the test can fail
    skipped = [r for r in record.readings if graded_reading(r) is None and r.get("value") is not None]
    assert any(r["quantity"] == "ir_hotspot" and r.get("graded") is False for r in skipped)
    everything = [Reading(r["quantity"], r["value"], r["chainage_m"]) for r in record.readings
                  if r.get("chainage_m") is not None and r.get("value") is not None]
    assert sum(g["readings"] for g in compute_grades(everything)) > sum(g["readings"] for g in summary)
    # report.html shows exactly the summary's grade, score and reading count per segment
    assert main(["report", str(short_bench)]) == 0
    text = (short_bench / "report.html").read_text()
    section = text[text.index("<section id='grades'>"):]
    rows = re.findall(r"<tr>(.*?)</tr>", section, flags=re.S)
    cells = [[html.unescape(re.sub(r"<[^>]+>", "", c)).strip() for c in re.findall(r"<td>(.*?)</td>", row, flags=re.S)]
             for row in rows]
    cells = [c for c in cells if c]
    assert len(cells) >= len(summary)
    for g, row in zip(summary, cells, strict=False):
        assert row[0] == f"{g['start_m']:g}-{g['end_m']:g}"
        assert row[1].split()[0] == g["grade"]
        assert row[2] == f"{g['score']:.2f}"
        assert row[-1] == str(g["readings"])
