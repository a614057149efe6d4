"""`trenchbot eval fig13` as a shortcut for the fig13 suite (table1 and movingai: tests/planners/test_planner_cli.py)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from trenchbot.core.cli import main
from trenchbot.core.errors import ConfigError
from trenchbot.evaluation.adapters.slam import bag_digest, run_fig13_setting
from trenchbot.evaluation.plan import plan_runs
from trenchbot.evaluation.spec import load_spec
from trenchbot.plugins.slam.cli import FIG13_COLUMNS, FIG13_FINE, fig13_overrides, fig13_points


def _run_ids(overrides: list[str]) -> list[str]:
    return [r.run_id for r in plan_runs(*load_spec("suite:fig13", overrides))]


def test_fig13_settings_are_the_suites_plus_the_finer_grid():
    spec, _ = load_spec("suite:fig13")
    assert fig13_points(fine=False) == spec.points
    fine = fig13_points()
    settings = [p["setting"] for p in fine]
    assert len(settings) == len(set(settings)) == len(spec.points) + len(FIG13_FINE) - 3  # 3 already in the suite
    assert settings[-2:] == ["fixed-keyframe", "kiss-icp"]  # the baselines last
    assert all(p["slam"] == "adaptive" for p in fig13_points(baselines=False))
    # the shortcut's runs of the suite's settings are the suite's runs (same ids: shared results)
    suite = _run_ids([])
    assert _run_ids(fig13_overrides(fine=False)) == suite
    assert set(suite) < set(_run_ids(fig13_overrides()))
    assert len(set(_run_ids(fig13_overrides(fine=False, duration=20.0))) & set(suite)) == 0
    with pytest.raises(ConfigError, match="--duration must be positive"):
        fig13_overrides(duration=0.0)


def test_fig13_cli_defaults_are_the_suites():
    import typer.main
    from trenchbot.core.cli import build_app

    command = typer.main.get_command(build_app()).commands["eval"].commands["fig13"]
    defaults = {p.name: p.default for p in command.params}
    assert (defaults["fine"], defaults["baselines"], defaults["bag"]) == (True, True, None)
    sets = fig13_overrides(fine=False, duration=defaults["duration"], seed=defaults["seed"])
    assert _run_ids(sets) == _run_ids([])


def test_a_given_bag_enters_the_run_id_by_content_and_is_checked(tmp_path):
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("a: 1\n")
    before = bag_digest(bag)
    ids = _run_ids(fig13_overrides(bag=bag, fine=False))
    (bag / "metadata.yaml").write_text("a: 2\n")
    assert bag_digest(bag) != before
    assert set(_run_ids(fig13_overrides(bag=bag, fine=False))).isdisjoint(ids)
    params = {"seed": 0, "run_id": "0" * 64, "artifact_dir": str(tmp_path / "art"), "setting": "x",
              "slam": "adaptive", "bag": str(bag), "bag_sha256": before}
    with pytest.raises(ConfigError, match="changed since the sweep was planned"):
        run_fig13_setting(params)
    with pytest.raises(ConfigError, match="no such bag"):
        fig13_overrides(bag=tmp_path / "nope")


def test_eval_fig13_shows_failed_replays(tmp_path, capsys):
    bag = tmp_path / "junk-bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("not a bag\n")
    out = tmp_path / "f13"
    assert main(["eval", "fig13", "--out", str(out), "--bag", str(bag), "--no-fine", "--no-baselines",
                 "-j", "1", "-q"]) == 1
    assert "6 runs planned: 0 already done, 0 finished, 6 failed" in capsys.readouterr().err
    with (out / "fig13.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6 and all(r["error"] and r["ate_m"] == "" for r in rows)
    assert (out / "fig13.png").is_file()


@pytest.mark.slow
def test_eval_fig13_on_a_short_bag_resumes_and_writes_its_files(tmp_path, capsys):
    out = tmp_path / "f13"
    args = ["eval", "fig13", "--out", str(out), "--duration", "4", "--no-fine", "-j", "2", "-q"]
    assert main(args) == 0
    assert "8 runs planned: 0 already done, 8 finished, 0 failed" in capsys.readouterr().err
    with (out / "fig13.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == FIG13_COLUMNS
    assert [r["setting"] for r in rows] == [p["setting"] for p in fig13_points(fine=False)]
    for row in rows:
        assert row["error"] == "" and 0 <= float(row["ate_m"]) < 0.5 and int(row["keyframes"]) >= 0
    data = json.loads((out / "fig13.json").read_text())
    assert Path(data["bag"]) == out / "cache" / "rough-30-4s-seed0" / "bag" and len(data["rows"]) == 8
    assert (out / "fig13.png").read_bytes()[:4] == b"\x89PNG"
    assert "# Suite `fig13`" in (out / "report" / "summary.md").read_text()
    assert main(args) == 0  # resumed: every replay already done
    assert "8 runs planned: 8 already done, 0 finished" in capsys.readouterr().err
    # the recorded bag given with --bag: same replays, same figures (the replay is deterministic)
    other = tmp_path / "given"
    assert main(["eval", "fig13", "--out", str(other), "--bag", data["bag"], "--no-fine", "--no-baselines",
                 "-j", "2", "-q"]) == 0
    given = json.loads((other / "fig13.json").read_text())["rows"]
    assert [r["ate_m"] for r in given] == [r["ate_m"] for r in data["rows"][:6]]
