"""Profile input that used to be accepted silently (issue 23): unknown mission keys, non-finite or
unbounded durations, empty profiles, non-UTF-8 files; and a fuzz of the profile loader."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from trenchbot.core.cli import main
from trenchbot.core.errors import ConfigError, TrenchbotError
from trenchbot.core.profile import (
    MAX_MISSION_DURATION_S,
    available_profiles,
    empty_profile_reason,
    load_profile,
    read_yaml,
    require_runnable,
    validate_profile,
)


@pytest.mark.parametrize(("override", "path", "hint"), [
    ("mission.duraton_s=5", "mission.duraton_s", "did you mean 'duration_s'"),
    ("mission.control_rate=5", "mission.control_rate", "did you mean 'control_rate_hz'"),
    ("mission.stop_when_finshed=false", "mission.stop_when_finshed", "did you mean 'stop_when_finished'"),
    ("mission.zzz=1", "mission.zzz", "allowed: "),
    ("devcies={}", "devcies", "did you mean 'devices'"),
    ("robot.lenght=0.4", "robot.lenght", "did you mean 'length'"),
    ("logging.levle=debug", "logging.levle", "did you mean 'level'"),
])
def test_unknown_keys_name_the_key_path_the_allowed_keys_and_the_closest_one(override: str, path: str,
                                                                              hint: str) -> None:
    with pytest.raises(ConfigError, match="unknown key") as info:
        load_profile("bench", [override])
    message = str(info.value)
    assert info.value.key_path == path and path in message and hint in message
    assert "bench.yaml" in message
    if path.startswith("mission."):
        assert "duration_s" in message and "control_rate_hz" in message  # the allowed keys are listed


@pytest.mark.parametrize("value", [".inf", "-.inf", ".nan", "0", "-5", "1.0e10", "inf", "'60'x"])
def test_duration_must_be_finite_positive_and_bounded(value: str) -> None:
    with pytest.raises(ConfigError, match=r"mission\.duration_s"):
        load_profile("bench", [f"mission.duration_s={value}"])


@pytest.mark.parametrize("value", [0.001, 60, 3600, MAX_MISSION_DURATION_S])
def test_finite_durations_up_to_the_maximum_are_accepted(value: float) -> None:
    assert load_profile("bench", [f"mission.duration_s={value}"]).mission.duration_s == value


@pytest.mark.parametrize("value", [".inf", "0", "-1", ".nan", "1.0e6"])
def test_control_rate_must_be_finite_positive_and_bounded(value: str) -> None:
    with pytest.raises(ConfigError, match=r"mission\.control_rate_hz"):
        load_profile("bench", [f"mission.control_rate_hz={value}"])


def test_run_duration_option_is_checked_too(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "bench", "--duration", "inf", "--out", str(tmp_path / "r"), "-q"]) == 2
    assert "mission.duration_s" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_an_empty_profile_is_refused_by_run_and_named_by_check(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    prof = load_profile(empty)
    assert empty_profile_reason(prof) is not None
    with pytest.raises(ConfigError, match="has nothing to run"):
        require_runnable(prof, source=str(empty))
    assert main(["run", str(empty), "--out", str(tmp_path / "r"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "has nothing to run" in err and "empty.yaml" in err
    assert main(["check", str(empty)]) == 0
    assert "empty profile" in capsys.readouterr().err
    # disabled instances only: still nothing to run
    only_disabled = tmp_path / "disabled.yaml"
    only_disabled.write_text("devices:\n  sim: {type: trench-sim, enabled: false}\n")
    assert empty_profile_reason(load_profile(only_disabled)) is not None
    assert empty_profile_reason(load_profile("bench")) is None


def test_every_shipped_profile_still_validates(capsys: pytest.CaptureFixture[str]) -> None:
    names = list(available_profiles())
    assert {"base", "bench", "bench-nav", "replay-carmen", "robot"} <= set(names)
    for name in names:
        assert main(["check", name]) == 0, name
    out = capsys.readouterr()
    assert "unknown key" not in out.err


@pytest.mark.parametrize("suite", ["fig13", "planners-movingai", "slam-logs", "slam-rough", "table1", "table2"])
def test_every_shipped_suite_still_validates(suite: str, tmp_path: Path) -> None:
    assert main(["eval", "run", f"suite:{suite}", "--dry-run", "--out", str(tmp_path / suite), "-q"]) == 0


@pytest.mark.parametrize("payload", [b"name: caf\xe9\n", b"\xff\xfe\x00n\x00a", b"name: x\ndescription: \x80\n"])
def test_non_utf8_profiles_are_a_config_error_with_line_and_byte(tmp_path: Path, payload: bytes,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "latin.yaml"
    path.write_bytes(payload)
    with pytest.raises(ConfigError, match=r"latin\.yaml: line \d+: not UTF-8 text: byte 0x[0-9a-f]{2} at byte \d+"):
        read_yaml(path)
    assert main(["check", str(path)]) == 2
    assert "not UTF-8" in capsys.readouterr().err


def test_a_utf8_bom_and_utf8_text_are_fine(tmp_path: Path) -> None:
    path = tmp_path / "bom.yaml"
    path.write_bytes(b"\xef\xbb\xbfextends: bench\ndescription: caf\xc3\xa9\n")
    assert load_profile(path).description == "café"


def test_deeply_nested_yaml_is_a_config_error(tmp_path: Path) -> None:
    path = tmp_path / "deep.yaml"
    path.write_text("a: " + "[" * 30000)
    with pytest.raises(ConfigError, match=r"deep\.yaml"):
        read_yaml(path)


# --------------------------------------------------------------------------- fuzz

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12), st.floats(allow_nan=True),
                    st.text(max_size=12))
keys = st.one_of(st.sampled_from(["name", "mission", "devices", "slam", "robot", "seed", "clock", "duration_s",
                                  "control_rate_hz", "type", "params", "enabled", "fusion", "logging", "level",
                                  "chassis", "shortcuts", "observers"]), st.text(max_size=8))
documents = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                          st.dictionaries(keys, inner, max_size=5)), max_leaves=25)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(documents)
def test_random_profile_documents_give_a_profile_or_a_config_error(doc: object) -> None:
    data = doc if isinstance(doc, dict) else {"mission": doc}
    try:
        prof = validate_profile(data, source="fuzz.yaml")
    except ConfigError as exc:
        assert "fuzz.yaml" in str(exc)
        return
    assert math.isfinite(prof.mission.duration_s) and 0 < prof.mission.duration_s <= MAX_MISSION_DURATION_S


BENCH_BYTES = (Path(__file__).resolve().parents[2] / "profiles" / "bench.yaml").read_bytes()


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.integers(0, len(BENCH_BYTES) - 1), st.binary(min_size=0, max_size=4)), max_size=6))
def test_mutated_profile_bytes_give_only_typed_errors(tmp_path: Path, edits: list[tuple[int, bytes]]) -> None:
    data = bytearray(BENCH_BYTES)
    for at, chunk in edits:
        data[at : at + len(chunk)] = chunk
    path = tmp_path / "mutated.yaml"
    path.write_bytes(bytes(data))
    try:
        load_profile(path)
    except TrenchbotError:
        pass
    except (yaml.YAMLError, UnicodeDecodeError, KeyError, TypeError, ValueError, AttributeError) as exc:
        pytest.fail(f"untyped {type(exc).__name__}: {exc}")
