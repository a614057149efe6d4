"""World sizes and counts are bounded, and the generator makes valid worlds for every length it
accepts (issue 23: seed 7 / 10 m failed its own check, 1e9 m took 8 GB, spacing 0.0001 hung)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from trenchbot.core.cli import main
from trenchbot.core.errors import ConfigError, TrenchbotError
from trenchbot.sim.generator import MAX_LENGTH_M, MIN_LENGTH_M, generate_world
from trenchbot.sim.world import (
    MAX_BRACKET_ARMS,
    MAX_CHANNEL_LENGTH_M,
    MAX_DEBRIS_STONES,
    MAX_FEATURES,
    MAX_SECTIONS,
    builtin_worlds,
    load_world,
    world_from_dict,
)

SWEEP_LENGTHS = [5.0, 5.01, 5.5, 6.3, 7.77, 9.99, 10.0, 12.345, 15.0, 17.5, 23.7, 30.0, 41.1, 50.0, 64.6, 77.0,
                 99.99, 100.0, 123.4, 150.0, 171.71, 199.99, 200.0]


@pytest.mark.parametrize("length", SWEEP_LENGTHS)
def test_generated_worlds_validate_for_every_length_and_seed(length: float) -> None:
    for seed in range(31):
        world = generate_world({"seed": seed, "length": length})
        assert world.main_length == pytest.approx(length)
        again = world_from_dict(yaml.safe_load(world.to_yaml()), source=f"seed {seed}, {length} m")
        assert again.main_length == pytest.approx(length)


@pytest.mark.parametrize("length", [5.0, 8.0, 10.0, 23.7, 60.0, 200.0])
def test_dense_generated_worlds_validate(length: float) -> None:
    for seed in range(0, 31, 6):
        options = {"seed": seed, "length": length, "dynamic": 2, "slopes": 5, "water_pools": 5,
                   "obstacles_per_10m": 5.0, "hanging_per_10m": 5.0, "pits_per_10m": 10.0, "gas_sources": 6,
                   "hot_spots": 6, "sand_fraction": 1.0, "roughness": 0.03}
        if length >= 40:
            options.update(bends=seed % 4, junctions=seed % 3)
        try:
            world = generate_world(options)
        except ConfigError as exc:  # only the documented "bends do not fit" refusal
            assert "bends do not fit" in str(exc)
            continue
        world_from_dict(yaml.safe_load(world.to_yaml()))


def test_the_issue_case_seed_7_length_10_is_valid(tmp_path: Path) -> None:
    out = tmp_path / "w.yaml"
    assert main(["world", "generate", "--seed", "7", "--length", "10", "--out", str(out)]) == 0
    assert load_world(out).main_length == pytest.approx(10.0)


@pytest.mark.parametrize("length", ["4.99", "200.01", "1e9", "nan", "inf", "-3"])
def test_generate_refuses_lengths_outside_its_range(tmp_path: Path, length: str,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "w.yaml"
    assert main(["world", "generate", "--length", length, "--out", str(out)]) == 2
    assert "length" in capsys.readouterr().err and not out.exists()
    assert MIN_LENGTH_M == 5.0 and MAX_LENGTH_M == 200.0


@pytest.mark.parametrize(("doc", "key"), [
    ({"trench": {"sections": [{"type": "straight", "length": 1e9}]}}, "trench.sections.0"),
    ({"trench": {"sections": [{"type": "straight", "length": 600}, {"type": "straight", "length": 600}]}},
     "trench.sections"),
    ({"trench": {"sections": [{"type": "straight", "length": 1}] * (MAX_SECTIONS + 1)}}, "trench.sections"),
    ({"trench": {"sections": []}}, "trench.sections"),
    ({"brackets": {"spacing": 0.0001}}, "brackets.spacing"),
    ({"brackets": {"spacing": 0.0}}, "brackets.spacing"),
    ({"trench": {"sections": [{"type": "straight", "length": 1000}]},
      "brackets": {"spacing": 0.2, "heights": [0.1 * k for k in range(1, 14)]}}, "brackets.spacing"),
    ({"trench": {"width": 1e6}}, "trench.width"),
    ({"trench": {"depth": float("inf")}}, "trench.depth"),
    ({"start": [float("nan"), 0, 0]}, "start"),
    ({"floor": {"roughness": {"correlation": 1e9}}}, "floor.roughness.correlation"),
    ({"obstacles": [{"type": "cylinder", "at": 3}] * (MAX_FEATURES + 1)}, "obstacles"),
    ({"gas": {"sources": [{"species": "CO", "at": 1, "peak": float("inf")}]}}, "gas.sources.0.peak"),
    ({"trench": {"junctions": [{"at": 5, "length": 5000}]}}, "trench.junctions.0.length"),
])
def test_oversized_or_non_finite_worlds_are_refused_quickly(doc: dict, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        world_from_dict(doc, source="big.yaml")
    assert key in str(info.value) and "big.yaml" in str(info.value)


def test_limits_are_reachable_and_documented() -> None:
    world = world_from_dict({"trench": {"sections": [{"type": "straight", "length": MAX_CHANNEL_LENGTH_M}]},
                             "brackets": {"spacing": 0.5},
                             "obstacles": [{"type": "debris", "at": 1.0 + k, "count": 100} for k in range(100)]})
    arms = ((MAX_CHANNEL_LENGTH_M - 0.5) / 0.5 + 1) * 4 * 2
    assert arms <= MAX_BRACKET_ARMS and world.main_length == MAX_CHANNEL_LENGTH_M
    assert sum(ob.count for ob in world.obstacles) == MAX_DEBRIS_STONES
    with pytest.raises(ConfigError, match=r"obstacles: 10001 debris stones in all: at most 10000"):
        world_from_dict({"obstacles": [{"type": "debris", "at": 1.0, "count": 100}] * 100
                         + [{"type": "debris", "at": 2.0, "count": 1}]})
    with pytest.raises(ConfigError, match=r"brackets\.spacing: \d+ bracket arms"):
        world_from_dict({"trench": {"sections": [{"type": "straight", "length": MAX_CHANNEL_LENGTH_M}]},
                         "brackets": {"spacing": 0.2}})


def test_a_world_file_of_1e9_metres_fails_at_load_not_at_build(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "long.yaml"
    path.write_text("trench:\n  sections: [{type: straight, length: 1.0e+9}]\n")
    assert main(["world", "show", str(path), "--out", str(tmp_path / "w.png")]) == 2
    err = capsys.readouterr().err
    assert "long.yaml" in err and "less than or equal to 1000" in err


def test_non_utf8_world_files_are_a_config_error(tmp_path: Path) -> None:
    path = tmp_path / "w.yaml"
    path.write_bytes(b"name: caf\xe9\n")
    with pytest.raises(ConfigError, match=r"w\.yaml: line 1: not UTF-8 text"):
        load_world(path)


@pytest.mark.parametrize(("args", "key"), [
    (["world", "map", "straight-30", "--resolution", "0.0001"], "resolution"),
    (["world", "map", "straight-30", "--resolution", "nan"], "resolution"),
    (["world", "map", "straight-30", "--resolution", "5"], "resolution"),
    (["world", "map", "straight-30", "--time", "inf"], "time"),
    (["sim", "record", "--world", "straight-30", "--duration", "inf"], "duration"),
    (["sim", "record", "--world", "straight-30", "--duration", "1e9"], "duration"),
    (["sim", "record", "--world", "straight-30", "--duration", "5", "--depth-rate", "1e6"], "depth-rate"),
    (["sim", "snapshot", "--world", "straight-30", "--at", "nan,0,0"], "at"),
])
def test_cli_sizes_are_bounded(tmp_path: Path, args: list[str], key: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*args, "--out", str(tmp_path / "o.yaml")]) == 2
    assert key in capsys.readouterr().err
    assert not (tmp_path / "o.yaml").exists()


def test_every_built_in_world_still_loads() -> None:
    worlds = builtin_worlds()
    assert len(worlds) >= 5
    for name in worlds:
        assert load_world(name).main_length > 0


# --------------------------------------------------------------------------- fuzz

numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**9))
feature = st.fixed_dictionaries({}, optional={"at": numbers, "offset": numbers, "radius": numbers,
                                              "type": st.sampled_from(["box", "cylinder", "pipe", "debris", "x"]),
                                              "channel": st.integers(-1, 3), "height": numbers})
world_docs = st.fixed_dictionaries({}, optional={
    "trench": st.fixed_dictionaries({}, optional={
        "width": numbers, "depth": numbers,
        "sections": st.lists(st.fixed_dictionaries({"type": st.sampled_from(["straight", "bend", "zigzag"])},
                                                   optional={"length": numbers, "angle_deg": numbers,
                                                             "radius": numbers}), max_size=4),
        "junctions": st.lists(st.fixed_dictionaries({"at": numbers}, optional={"length": numbers}), max_size=2)}),
    "brackets": st.fixed_dictionaries({}, optional={"spacing": numbers, "start": numbers,
                                                    "heights": st.lists(numbers, max_size=4)}),
    "obstacles": st.lists(feature, max_size=4),
    "floor": st.fixed_dictionaries({}, optional={"pits": st.lists(feature, max_size=3),
                                                 "slopes": st.lists(st.fixed_dictionaries(
                                                     {"at": numbers, "length": numbers, "angle_deg": numbers}),
                                                     max_size=3)}),
    "start": st.lists(numbers, min_size=3, max_size=3),
    "seed": numbers,
})


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(world_docs)
def test_random_world_documents_give_a_bounded_world_or_a_config_error(doc: dict) -> None:
    try:
        world = world_from_dict(doc, source="fuzz.yaml")
    except ConfigError as exc:
        assert "fuzz.yaml" in str(exc)
        return
    assert math.isfinite(world.main_length) and 0 < world.main_length <= MAX_CHANNEL_LENGTH_M
    assert world.brackets.spacing >= 0.2


BUILTIN = sorted(builtin_worlds().values())


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(BUILTIN), st.lists(st.tuples(st.floats(0, 1), st.binary(max_size=4)), max_size=6))
def test_mutated_world_bytes_give_only_typed_errors(path: Path, edits: list[tuple[float, bytes]]) -> None:
    import tempfile

    data = bytearray(path.read_bytes())
    for where, chunk in edits:
        at = int(where * (len(data) - 1))
        data[at : at + len(chunk)] = chunk
    with tempfile.TemporaryDirectory() as folder:
        mutated = Path(folder) / "mutated.yaml"
        mutated.write_bytes(bytes(data))
        try:
            world = load_world(mutated)
        except TrenchbotError:
            return
        except (yaml.YAMLError, UnicodeDecodeError, KeyError, TypeError, ValueError, AttributeError) as exc:
            pytest.fail(f"untyped {type(exc).__name__}: {exc}")
        assert np.isfinite(world.main_length) and world.main_length <= MAX_CHANNEL_LENGTH_M
