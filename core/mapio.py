"""Occupancy grids on disk in ROS map_server format: a PGM image plus a YAML description.

YAML keys (map_server): ``image``, ``resolution``, ``origin: [x, y, yaw]``, ``negate``,
``occupied_thresh``, ``free_thresh``, optional ``mode`` (trinary | scale | raw). The PGM's top row
is the map's highest y, so rows are flipped against :class:`OccupancyGrid` (row 0 = lowest y).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from trenchbot.core.errors import ConfigError
from trenchbot.core.fileio import atomic_write_bytes, atomic_write_text
from trenchbot.core.messages import OccupancyGrid, Pose2D

FREE_PIXEL, OCCUPIED_PIXEL, UNKNOWN_PIXEL = 254, 0, 205


def save_map(grid: OccupancyGrid, yaml_path: str | Path, *, occupied_thresh: float = 0.65, free_thresh: float = 0.196) -> Path:
    """Write ``NAME.pgm`` beside ``NAME.yaml`` (trinary mode, map_saver's convention); returns the YAML path."""
    yaml_path = Path(yaml_path)
    yaml_path.parent.mkdir(parents=True, exist_ok=True)
    pgm_path = yaml_path.with_suffix(".pgm")
    data = grid.data
    pixels = np.full(data.shape, UNKNOWN_PIXEL, dtype=np.uint8)
    pixels[(data >= 0) & (data <= free_thresh * 100)] = FREE_PIXEL
    pixels[data >= occupied_thresh * 100] = OCCUPIED_PIXEL
    pixels = pixels[::-1]
    header = f"P5\n# trenchbot map\n{grid.width} {grid.height}\n255\n".encode("ascii")
    atomic_write_bytes(pgm_path, header + pixels.tobytes())
    meta = {
        "image": pgm_path.name,
        "mode": "trinary",
        "resolution": float(grid.resolution),
        "origin": [float(grid.origin.x), float(grid.origin.y), float(grid.origin.yaw)],
        "negate": 0,
        "occupied_thresh": occupied_thresh,
        "free_thresh": free_thresh,
    }
    atomic_write_text(yaml_path, yaml.safe_dump(meta, sort_keys=False))
    return yaml_path


def read_pgm(path: Path) -> np.ndarray:
    """A binary (P5) or ASCII (P2) PGM as a uint8/uint16 array, top row first."""
    raw = path.read_bytes()
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        while pos < len(raw) and raw[pos : pos + 1].isspace():
            pos += 1
        if raw[pos : pos + 1] == b"#":
            while pos < len(raw) and raw[pos : pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(raw) and not raw[pos : pos + 1].isspace():
            pos += 1
        if start == pos:
            raise ConfigError("truncated PGM header", source=str(path))
        tokens.append(raw[start:pos])
    magic = tokens[0]
    try:
        width, height, maxval = (int(t) for t in tokens[1:4])
    except ValueError:
        raise ConfigError("PGM header sizes are not integers", source=str(path)) from None
    if magic not in (b"P5", b"P2") or width <= 0 or height <= 0 or not 0 < maxval < 65536:
        raise ConfigError(f"not a PGM image (magic {magic!r}, {width}x{height}, max {maxval})", source=str(path))
    if magic == b"P2":
        values = np.array(raw[pos:].split(), dtype=np.int64)
    else:
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        values = np.frombuffer(raw[pos + 1 :], dtype=dtype)
    if values.size < width * height:
        raise ConfigError(f"PGM has {values.size} pixels, header says {width}x{height}", source=str(path))
    return values[: width * height].reshape(height, width)


def load_map(yaml_path: str | Path) -> OccupancyGrid:
    """Read a map_server YAML + image into an :class:`OccupancyGrid` (row 0 = lowest y)."""
    yaml_path = Path(yaml_path)
    try:
        meta: dict[str, Any] = yaml.safe_load(yaml_path.read_text()) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read map YAML: {exc}", source=str(yaml_path)) from None
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise ConfigError("missing key", source=str(yaml_path), key_path=key)
    image = Path(str(meta["image"]))
    if not image.is_absolute():
        image = yaml_path.parent / image
    if image.suffix.lower() not in (".pgm",):
        raise ConfigError(f"only PGM images are supported, got {image.name}", source=str(yaml_path), key_path="image")
    if not image.is_file():
        raise ConfigError(f"image {image} not found", source=str(yaml_path), key_path="image")
    pixels = read_pgm(image).astype(np.float64)
    maxval = 255.0 if pixels.max(initial=0) <= 255 else 65535.0
    negate = bool(meta.get("negate", 0))
    occ = (pixels / maxval) if negate else (maxval - pixels) / maxval
    occupied = float(meta.get("occupied_thresh", 0.65))
    free = float(meta.get("free_thresh", 0.196))
    mode = meta.get("mode", "trinary")
    data = np.full(pixels.shape, -1, dtype=np.int8)
    if mode == "scale":
        data[occ > occupied] = 100
        data[occ < free] = 0
        between = (occ >= free) & (occ <= occupied)
        data[between] = np.round(99 * (occ[between] - free) / max(occupied - free, 1e-9)).astype(np.int8)
    elif mode == "raw":
        data = np.clip(pixels, -1, 100).astype(np.int8)
    else:
        data[occ > occupied] = 100
        data[occ < free] = 0
    try:
        origin = [float(v) for v in meta["origin"]]
        resolution = float(meta["resolution"])
    except (TypeError, ValueError):
        raise ConfigError("origin must be [x, y, yaw] and resolution a number", source=str(yaml_path)) from None
    if len(origin) < 2:
        raise ConfigError("origin must be [x, y, yaw]", source=str(yaml_path), key_path="origin")
    yaw = origin[2] if len(origin) > 2 else 0.0
    return OccupancyGrid(resolution, Pose2D(origin[0], origin[1], yaw), data[::-1].copy())
