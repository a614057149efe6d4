"""The HTML report: self-contained, all sections, rendered by headless Chromium."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
from trenchbot.plugins.inspection.report import write_report

SECTIONS = ["summary", "route-map", "readings", "anomalies", "grades", "navigation", "states", "frames", "thresholds"]
HEADINGS = ["Summary", "Route on the map", "Readings along the chainage", "Anomalies", "Condition per segment",
            "Navigation", "Mission state transitions", "Captured frames", "Alarm thresholds used"]


@pytest.fixture(scope="module")
def finished_run(run_mission, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    env = {"gas": [["CH4", 7.0, 14.0, 0.8]], "hot_spots": [[3.0, 30.0, 0.5]], "humidity": 91.0}
    mission = {"length_m": 10.0, "checkpoint_every_m": 5.0, "checkpoint_sample_s": 1.0, "hold_timeout_s": 5.0}
    runtime = run_mission(out, env, mission, duration=90.0, monitor={"report": True})
    return runtime, out


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


def test_the_run_writes_a_self_contained_report(finished_run) -> None:
    _, out = finished_run
    html = (out / "report.html").read_text()
    for section in SECTIONS:
        assert f"id='{section}'" in html, section
    assert "<script" not in html.lower()
    refs = re.findall(r"""(?:src|href)\s*=\s*['"]([^'"]*)['"]""", html)
    assert refs and all(r.startswith("data:image/png;base64,") for r in refs), [r[:40] for r in refs]
    assert "http://" not in html and "https://" not in html
    assert "Partial report" not in html
    for png in ("route_map.png", "readings.png", "grades.png", "navigation.png"):
        assert (out / "report" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_report_tables_hold_the_alarms_and_grades(finished_run) -> None:
    _, out = finished_run
    summary = json.loads((out / "summary.json").read_text())
    html = (out / "report.html").read_text()
    anomalies = html.split("id='anomalies'")[1].split("</section>")[0]
    assert anomalies.count("<tr>") - 1 == len(summary["alarms"]) > 0  # one row per raise (+ header)
    rules = {a["rule"] for a in summary["alarms"]}
    assert {"ch4", "ir_hotspot", "humidity"} <= rules
    grades = html.split("id='grades'")[1].split("</section>")[0]
    assert grades.count("<tr>") - 1 == len(summary["grades"]) == 2


def test_rewriting_the_report_from_the_record_is_deterministic(finished_run, tmp_path: Path) -> None:
    _, out = finished_run
    first = (out / "report.html").read_text()
    again = write_report(out, out=tmp_path / "again.html").read_text()
    strip = re.compile(r"data:image/png;base64,[A-Za-z0-9+/=]+")  # PNG bytes may carry metadata
    assert strip.sub("", first).replace(str(out / "inspection"), "") == strip.sub("", again).replace(
        str(out / "inspection"), "")


@pytest.mark.skipif(chromium() is None, reason="chromium is not installed (apt-get install -y chromium)")
def test_headless_chromium_renders_every_section(finished_run, tmp_path: Path) -> None:
    _, out = finished_run
    browser = chromium()
    assert browser is not None
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run",
             "--disable-component-update", "--disable-sync"]
    url = (out / "report.html").resolve().as_uri()
    with tempfile.TemporaryDirectory() as profile:
        dom = subprocess.run([browser, *flags, f"--user-data-dir={profile}", "--dump-dom", url],
                             capture_output=True, text=True, timeout=120)
    assert dom.returncode == 0, dom.stderr[-2000:]
    rendered = dom.stdout
    for section, heading in zip(SECTIONS, HEADINGS, strict=True):
        assert re.search(rf'<section id="{section}"><h2>{re.escape(heading)}</h2>', rendered), section
    assert rendered.count("<img") >= 5  # the four figures and at least one frame
    shot = tmp_path / "report.png"
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([browser, *flags, f"--user-data-dir={profile}", f"--screenshot={shot}",
                        "--window-size=1300,3000", url], capture_output=True, timeout=120, check=True)
    assert shot.read_bytes()[:4] == b"\x89PNG" and shot.stat().st_size > 20_000
