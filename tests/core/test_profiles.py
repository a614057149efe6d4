"""Profiles: extends, overrides, validation errors that name the file, key path and allowed values."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest
from trenchbot.core.errors import ConfigError
from trenchbot.core.profile import (
    apply_override,
    available_profiles,
    deep_merge,
    load_profile,
    parse_override,
)


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path


@dataclass
class Result:
    returncode: int
    stdout: str
    stderr: str


def cli(*args: str, env_path: Path | None = None) -> Result:
    """Run the CLI in-process (the console script itself is exercised in test_run_cli)."""
    import contextlib
    import io
    import os

    from trenchbot.core.cli import main

    out, err = io.StringIO(), io.StringIO()
    old = os.environ.get("TRENCHBOT_PROFILE_PATH")
    if env_path is not None:
        os.environ["TRENCHBOT_PROFILE_PATH"] = str(env_path)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(list(args))
    finally:
        if env_path is not None:
            if old is None:
                os.environ.pop("TRENCHBOT_PROFILE_PATH", None)
            else:
                os.environ["TRENCHBOT_PROFILE_PATH"] = old
    return Result(code, out.getvalue(), err.getvalue())


def test_extends_merges_mappings_and_replaces_lists(tmp_path):
    write(tmp_path, "parent", "seed: 3\nmission: {duration_s: 5}\nshortcuts: {w: [a.b, c.d, e.f]}\nrobot: {length: 0.6}\n")
    child = write(tmp_path, "child", "extends: parent\nshortcuts: {w: [x.y]}\nrobot: {width: 0.4}\n")
    p = load_profile(str(child), validate_plugins=False)
    assert p.name == "child"
    assert p.seed == 3
    assert p.mission.duration_s == 5
    assert p.shortcuts["w"] == ["x.y"]  # lists are replaced, not merged
    assert (p.robot.length, p.robot.width) == (0.6, 0.4)


def test_extends_cycle_is_an_error(tmp_path):
    write(tmp_path, "a", "extends: b\n")
    b = write(tmp_path, "b", "extends: a\n")
    with pytest.raises(ConfigError, match="cycle"):
        load_profile(str(b), validate_plugins=False)


def test_overrides_scalars_lists_and_appends():
    data = {"slam": {"params": {}}, "mission": {"points": [[0, 0], [1, 1]]}}
    for text in ("slam.params.theta_deg=10", "mission.points.1.0=5", "mission.points.+=[7, 7]", "seed=4"):
        apply_override(data, *parse_override(text))
    assert data["slam"]["params"]["theta_deg"] == 10
    assert data["mission"]["points"] == [[0, 0], [5, 1], [7, 7]]
    assert data["seed"] == 4
    with pytest.raises(ConfigError, match="out of range"):
        apply_override(data, *parse_override("mission.points.9=1"))
    with pytest.raises(ConfigError, match=r"key\.path=value"):
        parse_override("no-equals-sign")


def test_deep_merge_does_not_mutate_inputs():
    base = {"a": {"b": 1}}
    merged = deep_merge(base, {"a": {"c": 2}})
    assert merged == {"a": {"b": 1, "c": 2}} and base == {"a": {"b": 1}}


def test_every_shipped_profile_validates(trenchbot_registry):
    names = available_profiles()
    assert {"base", "bench", "loopback"} <= set(names)
    for name in names:
        load_profile(name, registry=trenchbot_registry)


@pytest.mark.parametrize("name", sorted(available_profiles()))
def test_trenchbot_check_exits_0_on_every_shipped_profile(name):
    result = cli("check", name, "--json")
    assert result.returncode == 0, result.stderr
    assert f'"name": "{name}"' in result.stdout


def test_misspelt_plugin_name_exits_2_with_key_path_and_suggestion(tmp_path):
    write(tmp_path, "typo", "extends: loopback\nslam: {type: dead-reckonin}\n")
    result = cli("check", "typo", env_path=tmp_path)
    assert result.returncode == 2
    assert "typo.yaml" in result.stderr
    assert "slam.type" in result.stderr
    assert "did you mean 'dead-reckoning'" in result.stderr
    assert "Traceback" not in result.stderr


def test_wrong_typed_parameter_exits_2_naming_parameter_and_type(tmp_path):
    write(tmp_path, "badtype", "extends: loopback\ndevices:\n  lidar: {type: loopback-lidar, params: {rate_hz: fast}}\n")
    result = cli("check", "badtype", env_path=tmp_path)
    assert result.returncode == 2
    err = " ".join(result.stderr.split())
    assert "devices.lidar.params.rate_hz" in err
    assert "valid number" in err and "'fast'" in err


def test_wrong_override_type_exits_2():
    result = cli("check", "loopback", "--set", "devices.lidar.params.beams=many")
    assert result.returncode == 2
    assert "devices.lidar.params.beams" in result.stderr


def test_unknown_key_and_bad_enum_name_the_allowed_values(tmp_path):
    write(tmp_path, "bad", "extends: base\nclock: sundial\nrobt: {}\n")
    result = cli("check", "bad", env_path=tmp_path)
    assert result.returncode == 2
    err = " ".join(result.stderr.split())
    assert "clock" in err and "'simulated' or 'wall'" in err
    assert "robt: unknown key" in err


def test_invalid_yaml_names_the_line(tmp_path):
    write(tmp_path, "broken", "name: x\ndevices: [unclosed\n")
    result = cli("check", "broken", env_path=tmp_path)
    assert result.returncode == 2
    assert "line 3" in result.stderr or "line 2" in result.stderr


def test_unknown_profile_suggests_close_names():
    result = cli("check", "loopbak")
    assert result.returncode == 2
    assert "did you mean 'loopback'" in result.stderr


def test_check_prints_resolved_defaults_and_overrides():
    result = cli("check", "loopback", "--set", "devices.lidar.params.beams=360", "--json")
    assert result.returncode == 0, result.stderr
    import json

    resolved = json.loads(result.stdout)
    assert resolved["devices"]["lidar"]["params"]["beams"] == 360
    assert resolved["devices"]["lidar"]["params"]["range_max"] == 12.0  # default filled in
    assert resolved["robot"]["length"] == 0.5


def test_shortcuts_expand_to_their_key_paths(tmp_path):
    write(tmp_path, "short", "extends: loopback\nshortcuts:\n  beams: [devices.lidar.params.beams]\n")
    from trenchbot.core.profile import load_profile as load

    p = load(str(tmp_path / "short.yaml"), shortcuts={"beams": 360})
    assert p.devices["lidar"].params["beams"] == 360
    with pytest.raises(ConfigError, match="no --world shortcut"):
        load(str(tmp_path / "short.yaml"), shortcuts={"world": "x"})


def test_run_world_option_on_a_profile_without_the_shortcut_exits_2():
    result = cli("run", "loopback", "--world", "straight-30", "-q")
    assert result.returncode == 2
    assert "no --world shortcut" in result.stderr


def test_extending_profile_gives_the_order_of_the_stages_it_lists(tmp_path):
    write(tmp_path, "p", "perception:\n  a: {type: x}\n  b: {type: y}\n")
    write(tmp_path, "c", "extends: p\nperception:\n  a: {type: z}\n  d: {type: w}\n  b: {type: y}\n")
    from trenchbot.core.profile import load_raw

    data, _ = load_raw(str(tmp_path / "c.yaml"))
    assert list(data["perception"]) == ["a", "d", "b"]
    assert data["perception"]["a"] == {"type": "z"}


def test_usage_errors_exit_2_with_a_message():
    result = cli("run", "--bogus")
    assert result.returncode == 2
    assert "No such option" in result.stderr
    assert cli("check").returncode == 2
