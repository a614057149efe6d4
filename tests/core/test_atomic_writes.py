"""Result files are replaced atomically: a failure mid-write leaves the old file as it was."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest
from trenchbot.core import fileio
from trenchbot.core.fileio import (
    atomic_open,
    atomic_savefig,
    atomic_write_bytes,
    atomic_write_text,
    format_size,
    output_size_line,
    tree_size,
)


class Boom(RuntimeError):
    pass


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.mark.parametrize("size", [0, 1, 4096, 1_000_003])
def test_text_and_bytes_round_trip(tmp_path: Path, size: int) -> None:
    rng = np.random.default_rng(size)
    data = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
    target = tmp_path / "sub" / "data.bin"  # the folder is created
    assert atomic_write_bytes(target, data) == target and target.read_bytes() == data
    text = "é\n" * size
    atomic_write_text(tmp_path / "t.txt", text)
    assert (tmp_path / "t.txt").read_text(encoding="utf-8") == text
    assert leftovers(tmp_path) == [] and leftovers(tmp_path / "sub") == []
    mode = stat.S_IMODE((tmp_path / "t.txt").stat().st_mode)
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask  # an ordinary file, not mkstemp's 0600


@pytest.mark.parametrize("written", [0, 10, 100_000])
def test_a_failure_mid_write_keeps_the_old_file(tmp_path: Path, written: int) -> None:
    target = tmp_path / "summary.json"
    atomic_write_text(target, json.dumps({"old": True}))
    with pytest.raises(Boom), atomic_open(target) as fh:
        fh.write("{" + "x" * written)  # half a new file
        raise Boom
    assert json.loads(target.read_text()) == {"old": True}
    assert leftovers(tmp_path) == []


def test_a_failing_fsync_or_rename_keeps_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "profile.yaml"
    target.write_text("old: 1\n")
    for name in ("fsync", "replace"):
        with monkeypatch.context() as m:
            def fail(*_args: object, **_kw: object) -> None:
                raise OSError(28, "No space left on device")

            m.setattr(fileio.os, name, fail)
            with pytest.raises(OSError, match="No space"):
                atomic_write_text(target, "new: 2\n" * 1000)
        assert target.read_text() == "old: 1\n", name
        assert leftovers(tmp_path) == [], name


def test_a_figure_that_fails_to_render_keeps_the_old_png(tmp_path: Path) -> None:
    class HalfFigure:
        def savefig(self, fh: object, **kwargs: object) -> None:
            assert kwargs["format"] == "png" and kwargs["dpi"] == 50
            fh.write(b"\x89PNG half")  # type: ignore[attr-defined]
            raise Boom

    target = tmp_path / "plot.png"
    target.write_bytes(b"old png")
    with pytest.raises(Boom):
        atomic_savefig(HalfFigure(), target, dpi=50)
    assert target.read_bytes() == b"old png" and leftovers(tmp_path) == []

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    atomic_savefig(fig, target)
    plt.close(fig)
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_mode_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="mode must be"):
        atomic_open(tmp_path / "x", "a")  # type: ignore[call-overload]


def test_the_map_files_and_the_run_results_go_through_the_helper(tmp_path: Path, make_runtime,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """save_map, summary.json and profile.yaml: a write that fails leaves the previous files."""
    from trenchbot.core.mapio import save_map
    from trenchbot.core.messages import OccupancyGrid, Pose2D

    grid = OccupancyGrid(data=np.zeros((4, 5), dtype=np.int8), resolution=0.1, origin=Pose2D(0.0, 0.0, 0.0))
    save_map(grid, tmp_path / "map.yaml")
    before = {p: (tmp_path / p).read_bytes() for p in ("map.yaml", "map.pgm")}
    runtime = make_runtime("loopback", ["mission.duration_s=1"], output_dir=tmp_path / "run")
    assert runtime.run().status == "completed"
    run_files = {p: (tmp_path / "run" / p).read_bytes() for p in ("summary.json", "profile.yaml")}

    def fail(*_args: object, **_kw: object) -> None:
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(fileio.os, "fsync", fail)
    grid.data[:] = 100
    with pytest.raises(OSError):
        save_map(grid, tmp_path / "map.yaml")
    assert {p: (tmp_path / p).read_bytes() for p in before} == before
    again = make_runtime("loopback", ["mission.duration_s=2"], output_dir=tmp_path / "run")
    with pytest.raises(Exception):  # noqa: B017 - whichever error the runtime raises for the failed write
        again.run()
    assert {p: (tmp_path / "run" / p).read_bytes() for p in run_files} == run_files
    assert leftovers(tmp_path) == [] and leftovers(tmp_path / "run") == []


def test_output_size_line(tmp_path: Path) -> None:
    (tmp_path / "inspection").mkdir()
    (tmp_path / "inspection" / "operator.rrd").write_bytes(b"x" * 2_500_000)
    (tmp_path / "summary.json").write_bytes(b"x" * 17_000)
    os.symlink(tmp_path / "summary.json", tmp_path / "link.json")  # not counted twice
    assert tree_size(tmp_path) == 2_517_000
    assert output_size_line(tmp_path) == f"wrote 2.5 MB to {tmp_path} (operator.rrd 2.5 MB)"
    assert [format_size(n) for n in (0, 999, 1000, 27_412_345, 3 * 10**9)] == ["0 B", "999 B", "1.0 kB",
                                                                              "27.4 MB", "3.0 GB"]
    assert output_size_line(tmp_path / "missing") == f"wrote 0 B to {tmp_path / 'missing'}"
