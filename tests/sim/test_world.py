"""World model, generator and bad input."""

from __future__ import annotations

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from trenchbot.core.cli import main
from trenchbot.core.errors import ConfigError
from trenchbot.sim.generator import GeneratorOptions, generate_world
from trenchbot.sim.world import builtin_worlds, load_world, world_from_dict

from tests.sim.helpers import flat_world


def test_builtin_straight_channels_for_table_2():
    worlds = builtin_worlds()
    for length in (10, 20, 30):
        world = load_world(f"straight-{length}")
        assert world.main_length == pytest.approx(length)
        assert world.trench.width == pytest.approx(1.2)
    assert {"straight-10", "straight-20", "straight-30"} <= set(worlds)


def test_generator_same_seed_same_world_other_seed_other_world():
    a = generate_world(GeneratorOptions(seed=3, length=40, bends=2, junctions=1))
    b = generate_world(GeneratorOptions(seed=3, length=40, bends=2, junctions=1))
    c = generate_world(GeneratorOptions(seed=4, length=40, bends=2, junctions=1))
    assert a.to_yaml() == b.to_yaml()
    assert a.to_yaml() != c.to_yaml()
    assert a.main_length == pytest.approx(40.0)
    # the YAML round-trips through the loader unchanged
    assert world_from_dict(yaml.safe_load(a.to_yaml())).to_yaml() == a.to_yaml()


@pytest.mark.parametrize(
    ("patch", "key", "reason"),
    [
        ({"trench": {"width": -1.0}}, "trench.width", "greater than 0"),
        ({"trench": {"colour": "red"}}, "trench.colour", "unknown key"),
        ({"obstacles": [{"type": "sofa", "at": 3.0}]}, "obstacles.0", "sofa"),
        ({"brackets": {"heights": [0.3, 2.0]}}, "brackets.heights.1", "outside the trench"),
        ({"brackets": {"depth": 0.7}}, "brackets.depth", "past the centre"),
        ({"obstacles": [{"type": "box", "at": 50.0}]}, "obstacles.0.at", "past the end"),
        ({"obstacles": [{"type": "cylinder", "at": 3.0, "offset": 0.6, "radius": 0.1}]}, "obstacles.0.offset", "outside"),
        ({"trench": {"sections": [{"type": "bend", "angle_deg": 90, "radius": 0.3}]}}, "trench.sections.0.radius", "half the width"),
        ({"water": [{"start": 4.0, "end": 3.0}]}, "water.0.end", "not after"),
        ({"hanging_cables": [{"at": 2.0, "height": 1.4, "sag": 0.3}]}, "hanging_cables.0.height", "above the trench"),
    ],
)
def test_bad_worlds_name_the_key_and_the_reason(patch, key, reason):
    base = {"trench": {"sections": [{"type": "straight", "length": 10.0}]}}
    for k, v in patch.items():
        if isinstance(v, dict) and k in base:
            base[k] = {**base[k], **v}
        else:
            base[k] = v
    with pytest.raises(ConfigError) as err:
        world_from_dict(base, source="w.yaml")
    text = str(err.value)
    assert key in text, text
    assert reason in text, text
    assert text.startswith("w.yaml")


def test_cli_exit_status_2_on_a_bad_world_file(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("trench:\n  width: -1\n")
    assert main(["world", "map", str(bad), "--out", str(tmp_path / "m.yaml")]) == 2
    err = capsys.readouterr().err
    assert "trench.width" in err and "bad.yaml" in err
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text("obstacles:\n  - {type: sofa, at: 3}\n")
    assert main(["world", "show", str(unknown), "--out", str(tmp_path / "w.png")]) == 2
    assert "obstacles.0" in capsys.readouterr().err
    assert main(["world", "show", "no-such-world", "--out", str(tmp_path / "w.png")]) == 2
    broken = tmp_path / "broken.yaml"
    broken.write_text("trench: [1, 2\n")
    assert main(["world", "show", str(broken), "--out", str(tmp_path / "w.png")]) == 2
    assert "line" in capsys.readouterr().err


json_values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers(-5, 200) | st.text(max_size=6),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=12,
)
keys = st.sampled_from(["trench", "floor", "brackets", "obstacles", "water", "gas", "start", "hanging_cables", "seed", "x"])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(keys, json_values, max_size=4))
def test_fuzzed_world_files_fail_only_with_config_error(data):
    try:
        world_from_dict(data)
    except ConfigError as exc:
        assert str(exc)


def test_flat_helper_world_is_valid():
    assert flat_world().main_length == 10.0


def test_every_builtin_world_builds(tmp_path):
    from trenchbot.sim.simulator import scene_for

    for name in builtin_worlds():
        scene = scene_for(load_world(name))
        assert scene.triangles.shape[0] > 1000, name


def test_cli_generate_show_map(tmp_path, capsys):
    world = tmp_path / "w.yaml"
    assert main(["world", "generate", "--seed", "5", "--length", "20", "--bends", "1", "--out", str(world)]) == 0
    assert main(["world", "show", str(world), "--out", str(tmp_path / "w.png")]) == 0
    assert (tmp_path / "w.png").stat().st_size > 20_000
    assert main(["world", "map", str(world), "--resolution", "0.1", "--out", str(tmp_path / "map.yaml")]) == 0
    from trenchbot.core.mapio import load_map

    grid = load_map(tmp_path / "map.yaml")
    assert grid.resolution == 0.1
    assert 0.05 < (grid.data == 0).mean() < 0.9
    assert main(["world", "map", str(world), "--resolution", "0", "--out", str(tmp_path / "m2.yaml")]) == 2
    assert main(["world", "generate", "--length", "500", "--out", str(tmp_path / "x.yaml")]) == 2
