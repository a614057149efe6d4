"""Reader for the MovingAI grid benchmark: ``.map`` files and ``.scen`` scenario files.

``.map``: ``type octile``, ``height H``, ``width W``, ``map``, then exactly H rows of exactly W
characters (only blank lines may follow them; extra rows or trailing junk are an error with the
line number); passable ``.`` ``G`` ``S``, blocked ``@`` ``O`` ``T`` ``W`` (water is treated as blocked).
``.scen``: ``version 1`` then tab- or space-separated ``bucket map width height start_x start_y
goal_x goal_y optimal_length``; x = column, y = row, (0, 0) at the top left. CRLF line ends and a
missing ``version`` line are accepted. Anything else malformed is a :class:`ConfigError` naming
the file and line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from trenchbot.core.errors import ConfigError

PASSABLE = frozenset(".GS")
BLOCKED = frozenset("@OTW")


@dataclass(slots=True)
class GridMap:
    """A MovingAI map: ``blocked[row, col]`` is True for obstacles (row 0 = the file's first row)."""

    name: str
    blocked: np.ndarray

    @property
    def height(self) -> int:
        return int(self.blocked.shape[0])

    @property
    def width(self) -> int:
        return int(self.blocked.shape[1])


@dataclass(slots=True, frozen=True)
class Query:
    """One scenario line. ``start``/``goal`` are MovingAI (x, y) = (col, row)."""

    index: int
    bucket: int
    map_name: str
    width: int
    height: int
    start: tuple[int, int]
    goal: tuple[int, int]
    optimal: float

    @property
    def start_cell(self) -> tuple[int, int]:
        """(row, col)."""
        return self.start[1], self.start[0]

    @property
    def goal_cell(self) -> tuple[int, int]:
        return self.goal[1], self.goal[0]


def _lines(path: Path) -> list[str]:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror or exc}", source=str(path)) from None
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(f"non-ASCII byte 0x{raw[exc.start]:02x} at byte {exc.start}", source=f"{path}:{line}") from None
    return text.replace("\r\n", "\n").replace("\r", "\n").split("\n")


def read_map(path: str | Path) -> GridMap:
    """Parse a MovingAI ``.map`` file."""
    path = Path(path)
    lines = _lines(path)
    header: dict[str, str] = {}
    i = 0
    while i < len(lines):
        line = lines[i].strip()
        i += 1
        if not line:
            continue
        if line.lower() == "map":
            break
        key, _, value = line.partition(" ")
        if key.lower() not in ("type", "height", "width"):
            raise ConfigError(f"unexpected header line {line[:40]!r} (expected type/height/width/map)", source=f"{path}:{i}")
        header[key.lower()] = value.strip()
    else:
        raise ConfigError("no 'map' line: not a MovingAI map", source=str(path))
    for key in ("height", "width"):
        if key not in header:
            raise ConfigError(f"header has no '{key}' line", source=str(path))
        if not header[key].isdigit() or int(header[key]) <= 0:
            raise ConfigError(f"{key} must be a positive integer, got {header[key]!r}", source=str(path))
    if header.get("type", "octile") != "octile":
        raise ConfigError(f"only 'type octile' maps are supported, got {header['type']!r}", source=str(path))
    height, width = int(header["height"]), int(header["width"])
    rest = lines[i:]
    while rest and not rest[-1].strip():
        rest.pop()
    body = rest[:height]
    if len(body) < height:
        raise ConfigError(f"map has {len(body)} rows, header says {height}", source=str(path))
    if len(rest) > height:
        extra = rest[height:]
        first = next(k for k, row in enumerate(extra) if row.strip())
        raise ConfigError(
            f"{len(extra)} lines after the {height} rows the header declares (first: {extra[first][:40]!r}); "
            "only blank lines may follow the map",
            source=f"{path}:{i + height + first + 1}",
        )
    for r, row in enumerate(body):  # every row's length before allocating the grid the header asks for
        if len(row) != width:
            raise ConfigError(f"row has {len(row)} cells, header says width {width}", source=f"{path}:{i + r + 1}")
    blocked = np.zeros((height, width), dtype=bool)
    legal = PASSABLE | BLOCKED
    for r, row in enumerate(body):
        bad = set(row) - legal
        if bad:
            col = min(row.index(ch) for ch in bad)
            raise ConfigError(f"unknown terrain {row[col]!r} at column {col}", source=f"{path}:{i + r + 1}")
        blocked[r] = np.frombuffer(row.encode("ascii"), dtype=np.uint8) != ord(".")
        if "G" in row or "S" in row:
            codes = np.frombuffer(row.encode("ascii"), dtype=np.uint8)
            blocked[r] &= (codes != ord("G")) & (codes != ord("S"))
    return GridMap(path.stem, blocked)


def read_scen(path: str | Path) -> list[Query]:
    """Parse a MovingAI ``.scen`` file into queries (numbered from 0 in file order)."""
    path = Path(path)
    lines = _lines(path)
    queries: list[Query] = []
    for n, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        if line.lower().startswith("version"):
            if n != 1 and queries:
                raise ConfigError("'version' line after the first query", source=f"{path}:{n}")
            continue
        fields = line.split("\t") if "\t" in line else line.split()
        if len(fields) != 9:
            raise ConfigError(f"expected 9 fields (bucket map width height sx sy gx gy optimal), got {len(fields)}",
                              source=f"{path}:{n}")
        try:
            bucket, width, height, sx, sy, gx, gy = (int(fields[k]) for k in (0, 2, 3, 4, 5, 6, 7))
            optimal = float(fields[8])
        except ValueError:
            raise ConfigError(f"non-numeric field in {line[:60]!r}", source=f"{path}:{n}") from None
        if width <= 0 or height <= 0 or not math.isfinite(optimal) or optimal < 0:
            raise ConfigError(f"bad size {width}x{height} or optimal length {optimal}", source=f"{path}:{n}")
        queries.append(Query(len(queries), bucket, fields[1], width, height, (sx, sy), (gx, gy), optimal))
    return queries


def check_query_fits(query: Query, grid: GridMap, source: str) -> None:
    """A :class:`ConfigError` when a scenario's declared size disagrees with its map."""
    if (query.width, query.height) != (grid.width, grid.height):
        raise ConfigError(
            f"query {query.index} is for a {query.width}x{query.height} map, the map is {grid.width}x{grid.height}",
            source=source,
        )
