"""Sweep specs: validation with key paths, expansion into runs, content-addressed run ids."""

from __future__ import annotations

import contextlib
import shutil
from pathlib import Path

import pytest
import yaml
from eval_helpers import synthetic_spec
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from trenchbot.core.errors import ConfigError
from trenchbot.evaluation.plan import plan_runs
from trenchbot.evaluation.spec import load_spec, suite_names, validate_spec


def plan(path: Path, overrides: list[str] | None = None):
    spec, p = load_spec(path, overrides or [])
    return plan_runs(spec, p)


def test_grid_expands_to_every_combination_and_seed(write_spec):
    runs = plan(write_spec())
    assert len(runs) == 2 * 2 * 3
    assert len({r.run_id for r in runs}) == len(runs)
    assert {(r.point["method"], r.point["difficulty"], r.seed) for r in runs} == {
        (m, d, s) for m in ("baseline", "proposed") for d in ("1.0", "2.0") for s in (0, 1, 2)
    }
    first = runs[0]
    assert first.params == {"method": "baseline", "difficulty": 1.0}
    job = first.job_params(Path("/x"))
    assert job["seed"] == first.seed and job["run_id"] == first.run_id and job["artifact_dir"] == "/x"


def test_explicit_points_cross_the_grid(write_spec):
    path = write_spec(axes={"method": ["baseline", "proposed"]},
                      points=[{"difficulty": 1.0, "sleep_s": 0.0}, {"difficulty": 3.0, "sleep_s": 0.0}],
                      seeds=[4, 9], report={"method": "method", "rows": ["difficulty"]})
    runs = plan(path)
    assert len(runs) == 2 * 2 * 2
    assert {r.seed for r in runs} == {4, 9}
    assert {r.point["difficulty"] for r in runs} == {"1.0", "3.0"}


def test_run_ids_are_stable_and_change_with_what_matters(write_spec, tmp_path):
    ids = [r.run_id for r in plan(write_spec())]
    assert ids == [r.run_id for r in plan(write_spec())]  # same spec, same ids (no hash(), no time)
    assert set(ids).isdisjoint(r.run_id for r in plan(write_spec(), ["revision=1"]))
    assert set(ids).isdisjoint(r.run_id for r in plan(write_spec(), ["params.sleep_s=0.0"]))
    shifted = {(r.point["method"], r.point["difficulty"], r.seed): r.run_id
               for r in plan(write_spec(), ["seeds.start=1"])}
    original = {(r.point["method"], r.point["difficulty"], r.seed): r.run_id for r in plan(write_spec())}
    # adding seeds keeps the ids of the seeds already run: a bigger sweep resumes the smaller one
    assert all(shifted[k] == original[k] for k in shifted if k in original)
    assert sum(k in original for k in shifted) == 2 * 2 * 2


def test_file_axes_hash_content_not_path(tmp_path, write_spec):
    data = tmp_path / "worlds"
    data.mkdir()
    (data / "a.txt").write_text("alpha")
    (data / "b.txt").write_text("beta")
    spec = synthetic_spec(axes={"method": ["baseline"], "world": {"glob": "worlds/*.txt", "kind": "file"}},
                          report={"method": "method", "rows": ["world"]})
    runs = plan(write_spec(spec))
    assert [r.point["world"] for r in runs[::3]] == ["a", "b"]
    assert runs[0].params["world"] == str((data / "a.txt").resolve())
    assert runs[0].identity["params"]["world"]["file"] == "a.txt"
    # the same files elsewhere: same ids
    other = tmp_path / "elsewhere"
    other.mkdir()
    shutil.copytree(data, other / "worlds")
    (other / "spec.yaml").write_text(yaml.safe_dump(spec))
    assert [r.run_id for r in plan(other / "spec.yaml")] == [r.run_id for r in runs]
    # changed content: new ids for that world only
    (data / "b.txt").write_text("beta, edited")
    again = plan(write_spec(spec))
    assert [r.run_id for r in again[:3]] == [r.run_id for r in runs[:3]]
    assert set(r.run_id for r in again[3:]).isdisjoint(r.run_id for r in runs[3:])


def test_profile_is_resolved_into_the_identity(write_spec):
    spec = synthetic_spec(profile="loopback", profile_overrides=["mission.duration_s=5"],
                          axes={"method": ["baseline"],
                                "dur": {"values": [5, 7], "target": "profile.mission.duration_s"}})
    runs = plan(write_spec(spec))
    assert len(runs) == 2 * 3
    assert runs[0].profile is not None and runs[0].profile["mission"]["duration_s"] == 5
    assert runs[3].profile["mission"]["duration_s"] == 7
    assert runs[0].profile["seed"] == runs[0].seed
    plugins = {tuple(p[:2]) for p in runs[0].identity["plugins"]}
    assert ("slam", "dead-reckoning") in plugins and ("device", "loopback-lidar") in plugins
    assert all(p[2] == "trenchbot" and p[3] for p in runs[0].identity["plugins"])
    assert "profile" in runs[0].job_params(Path("/tmp"))


def test_plugin_axes_are_checked_against_the_registry(write_spec):
    spec = synthetic_spec(axes={"method": {"values": ["dead-reckoning"], "plugin": "slam"}})
    runs = plan(write_spec(spec))
    assert runs[0].identity["plugins"][0][:3] == ["slam", "dead-reckoning", "trenchbot"]
    bad = synthetic_spec(axes={"method": {"values": ["dead-reckoning", "no-such-slam"], "plugin": "slam"}})
    with pytest.raises(ConfigError, match=r"axes\.method\.values\.1.*no-such-slam"):
        plan(write_spec(bad))


@pytest.mark.parametrize(
    ("changes", "pattern"),
    [
        ({"axes": {"method": {"valuez": [1]}}}, r"axes\.method\.valuez: unknown key"),
        ({"axes": {"method": {"values": []}}}, r"axes\.method.*at least one value"),
        ({"axes": {"seed": [1, 2]}}, r"reserved"),
        ({"seeds": [1, 1]}, r"seeds.*distinct"),
        ({"seeds": {"count": 0}}, r"seeds\.SeedRange\.count|seeds.*greater than or equal"),
        ({"task": "no_colon_here"}, r"task: .*module:function"),
        ({"report": {"method": "nope"}}, r"report\.method\.0: 'nope' is not an axis"),
        ({"report": {"method": "method", "rows": ["x"]}}, r"report\.rows\.0"),
        ({"paper": [{"where": {"zzz": 1}, "values": {"time_s": 1}}]}, r"paper\.0\.where\.zzz"),
        ({"paper": [{"where": {"method": "baseline"}, "values": {"speed": 1}}]}, r"paper\.0\.values\.speed"),
        ({"points": [{"method": "x"}]}, r"points\.0.*also a grid axis"),
        ({"suite": "bad name!"}, r"suite"),
        ({"bogus": 1}, r"bogus: unknown key"),
    ],
)
def test_bad_specs_name_the_key(write_spec, changes, pattern):
    path = write_spec(**changes)
    with pytest.raises(ConfigError, match=pattern) as info:
        plan(path)
    assert str(path) in str(info.value)


def test_bad_task_files_and_labels(write_spec, tmp_path):
    with pytest.raises(ConfigError, match=r"task: cannot import task module 'no_such_module'"):
        plan(write_spec(task="no_such_module:run"))
    with pytest.raises(ConfigError, match=r"has no function 'nothing'"):
        plan(write_spec(task="trenchbot.evaluation.synthetic:nothing"))
    with pytest.raises(ConfigError, match=r"axes\.world\.values\.0: no such file"):
        plan(write_spec(axes={"world": {"values": ["missing.txt"], "kind": "file"}}))
    with pytest.raises(ConfigError, match=r"axes\.world\.glob: glob 'nothing/\*' matches no file"):
        plan(write_spec(axes={"world": {"glob": "nothing/*", "kind": "file"}}))
    with pytest.raises(ConfigError, match=r"axes\.method: two values share the label"):
        plan(write_spec(axes={"method": ["1", 1]}, report={}))
    with pytest.raises(ConfigError, match=r"axes: two planned runs are identical"):
        plan(write_spec(axes={"method": {"values": {"a": 1, "b": 1}}}, report={}))


def test_yaml_errors_give_the_line(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("suite: x\naxes: [unclosed\n")
    with pytest.raises(ConfigError, match=r"broken\.yaml: line \d+, column \d+: invalid YAML"):
        load_spec(path)
    with pytest.raises(ConfigError, match=r"no such sweep spec file"):
        load_spec(tmp_path / "absent.yaml")
    with pytest.raises(ConfigError, match=r"unknown suite 'nope'"):
        load_spec("suite:nope")


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(
    st.sampled_from(["suite", "task", "axes", "seeds", "points", "metrics", "report", "paper", "params", "x"]),
    st.recursive(st.none() | st.booleans() | st.integers(-3, 3) | st.text(max_size=5),
                 lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=4), c, max_size=3),
                 max_leaves=8),
    max_size=6))
def test_fuzzed_specs_never_crash_validation(data):
    with contextlib.suppress(ConfigError):
        validate_spec(data, source="fuzz")


def test_shipped_suites_validate():
    assert {"table1", "table2", "fig13", "slam-logs", "planners-movingai"} <= set(suite_names())
    for name in suite_names():
        spec, _ = load_spec(f"suite:{name}")
        assert spec.suite == name
        assert spec.metrics, name
