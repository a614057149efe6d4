"""The Table 2 experiment's bookkeeping: cases, aggregation, the Markdown table, bad input."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from trenchbot.core.errors import ConfigError
from trenchbot.plugins.controllers.table2 import (
    COLUMNS,
    aggregate,
    format_table,
    make_cases,
    paired_differences,
    prepare_case,
    reduction,
    write_csv,
)


def test_cases_cover_channels_pairs_repeats_and_both_policies_deterministically() -> None:
    cases = make_cases(pairs=3, repeats=2)
    assert len(cases) == 3 * 3 * 2 * 2
    assert cases == make_cases(pairs=3, repeats=2)  # same seed, same experiment
    assert cases != make_cases(pairs=3, repeats=2, seed=1)
    for a, b in zip(cases[0::2], cases[1::2], strict=True):  # each run of one policy has its twin
        assert (a.fusion, b.fusion) == ("traditional", "proposed")
        assert (a.channel_m, a.pair, a.repeat, a.seed, a.start, a.goal, a.obstacle) == (
            b.channel_m, b.pair, b.repeat, b.seed, b.start, b.goal, b.obstacle)
    for case in cases:
        assert 0.5 < case.start[0] < case.goal[0] < case.channel_m
        assert case.obstacle["type"] in ("cylinder", "box")
    assert len({c.seed for c in cases}) == 3 * 3 * 2  # repeats differ in seed


def test_bad_experiment_parameters_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="at least 1"):
        make_cases(pairs=0)
    with pytest.raises(ConfigError, match="no built-in channel of 15 m"):
        make_cases(channels=[15])
    with pytest.raises(ConfigError, match="unknown fusion"):
        make_cases(fusions=["magic"])


def test_a_case_world_has_its_obstacle_and_its_map_no_moving_obstacle(tmp_path) -> None:
    from trenchbot.core.mapio import load_map
    from trenchbot.sim.world import load_world

    case = make_cases(pairs=1, repeats=1, channels=[10])[0]
    world_path, map_path, start, goal = prepare_case(case, tmp_path)
    world = load_world(world_path)
    assert len(world.dynamic_obstacles) == 1
    assert start[0] == pytest.approx(case.start[0], abs=1e-6)
    assert goal[0] == pytest.approx(case.goal[0], abs=1e-6)
    grid = load_map(map_path)
    row, col = grid.world_to_cell(case.obstacle["stop_at"], case.obstacle["offset"])
    assert grid.data[row, col] < 65  # the worker is not in the prior map: it is new to the robot


def rows() -> list[dict]:
    out = []
    for n, t_trad, t_prop in ((10, 50.0, 45.0), (20, 100.0, 95.0)):
        for fusion, t in (("traditional", t_trad), ("proposed", t_prop)):
            for repeat in range(2):
                out.append({"channel_m": n, "pair": 0, "repeat": repeat, "fusion": fusion, "success": True,
                            "time_s": t + repeat, "path_length_m": n * (1.1 if fusion == "traditional" else 1.0),
                            "collisions": 0, "min_clearance_m": 0.1, "tracking_error_m": 0.02})
    out.append({"channel_m": 10, "pair": 1, "repeat": 0, "fusion": "proposed", "success": False, "time_s": 999.0,
                "path_length_m": 3.0, "collisions": 1, "min_clearance_m": -0.01, "tracking_error_m": None})
    return out


def test_aggregation_uses_successful_runs_and_counts_collisions() -> None:
    table = aggregate(rows())
    assert table["10:proposed"]["runs"] == 3 and table["10:proposed"]["successes"] == 2
    assert table["10:proposed"]["time_s"] == pytest.approx(45.5)  # the failed run is left out of the mean
    assert table["10:proposed"]["collisions"] == 1
    assert table["10:proposed"]["min_clearance_m"] == pytest.approx(-0.01)
    # reductions as the paper computes them: over the sums of the channel means
    assert reduction(table, "time_s") == pytest.approx(100 * (1 - (45.5 + 95.5) / (50.5 + 100.5)))
    assert reduction(table, "path_length_m") == pytest.approx(100 * (1 - 30 / 33))


def test_the_markdown_table_sits_beside_the_paper(tmp_path) -> None:
    text = format_table(aggregate(rows()), pairs=1, repeats=2)
    assert "[79.4]" in text and "[61.2]" in text and "[24.6]" in text  # the paper's Table 2
    assert "17.8 %" in text and "6.5 %" in text
    assert "- 10 m: proposed no slower" in text and "no longer" in text
    write_csv(rows(), tmp_path / "results.csv")
    with (tmp_path / "results.csv").open() as handle:
        reader = csv.DictReader(handle)
        assert tuple(reader.fieldnames or ()) == COLUMNS
        assert len(list(reader)) == len(rows())


def test_missing_figures_print_as_dashes() -> None:
    table = aggregate([r for r in rows() if r["fusion"] == "proposed"])
    assert math.isnan(reduction(table, "time_s"))
    assert "| time | - | 17.8 % |" in format_table(table, pairs=1, repeats=2)


def test_paired_differences_pair_missions_where_both_arrived() -> None:
    data = rows()
    for r in data:
        r["path_excess_m"] = 0.004 if r["fusion"] == "proposed" else 0.002
    # a traditional failure drops its mission from the pairs, not just from its own column
    data.append({"channel_m": 20, "pair": 1, "repeat": 0, "fusion": "traditional", "success": False, "time_s": 300.0,
                 "path_length_m": 9.0, "path_excess_m": 0.0})
    data.append({"channel_m": 20, "pair": 1, "repeat": 0, "fusion": "proposed", "success": True, "time_s": 10.0,
                 "path_length_m": 1.0, "path_excess_m": 0.5})
    time = paired_differences(data, "time_s")
    assert time[10] == (2, pytest.approx(-5.0), pytest.approx(0.0))  # both repeats 5 s faster: no spread
    assert time[20][0] == 2 and time[20][1] == pytest.approx(-5.0)
    length = paired_differences(data, "path_length_m")
    assert length[10][1] == pytest.approx(-1.0) and length[20][1] == pytest.approx(-2.0)
    excess = paired_differences(data, "path_excess_m")
    assert excess[10][1] == pytest.approx(0.002)
    text = format_table(aggregate(data), pairs=2, repeats=2, paired={"time_s": time, "path_excess_m": excess})
    assert "| 10 | 2 | -5.00 +- 0.00 | - | +2.0 +- 0.0 |" in text


def test_paired_interval_is_the_t_interval() -> None:
    data = []
    for repeat, diff in enumerate((0.1, -0.3, 0.2, 0.4)):
        for fusion, t in (("traditional", 50.0), ("proposed", 50.0 + diff)):
            data.append({"channel_m": 10, "pair": 0, "repeat": repeat, "fusion": fusion, "success": True, "time_s": t})
    n, mean, half = paired_differences(data, "time_s")[10]
    d = np.array([0.1, -0.3, 0.2, 0.4])
    assert n == 4 and mean == pytest.approx(d.mean())
    assert half == pytest.approx(3.182446 * d.std(ddof=1) / 2, rel=1e-5)  # t(0.975, 3) = 3.1824
