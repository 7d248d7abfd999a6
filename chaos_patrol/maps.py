"""Patrol areas from standard maps: Nav2 map_server files, OccupancyGrid data, polygons.

A map is an occupancy grid in the ``map`` frame (REP-105). It comes from

* a Nav2 ``map_server`` YAML file with its PGM or PNG image (:func:`load_map`): ``image``,
  ``resolution``, ``origin`` [x, y, yaw], ``negate``, ``occupied_thresh``, ``free_thresh`` and
  ``mode`` (trinary, scale, raw) are read exactly as map_server reads them;
* the data of a ``nav_msgs/OccupancyGrid`` (:meth:`OccupancyMap.from_grid`), e.g. the
  transient-local ``map`` topic of a running map_server or SLAM node;
* an empty rectangle (:meth:`OccupancyMap.rectangle`), the patrol area when no map is given.

Unknown cells (grey in the image, -1 in the grid) count as occupied: the patrol never enters
space nobody has seen. Pixel row 0 of an image is the top of the map; grid row 0 is the row at
the origin, as in OccupancyGrid (``data[row * width + col]``, x along columns).

Targets for the security evaluation
-----------------------------------
A map YAML may carry an extra top-level key that map_server ignores::

    targets:                  # what an intruder may go for: assets and doors
      - {name: server_room, x: 4.5, y: 12.0, kind: asset}
      - {name: back_door, x: 29.0, y: 2.0, kind: door}

``name`` is unique, ``x``/``y`` are in the ``map`` frame [m], ``kind`` is ``asset`` or
``door``. A target lies in (or next to) free space the robot can reach; the evaluation asks
whether the robot comes within a detection radius of it. :attr:`OccupancyMap.targets` holds
them in file order.

Patrol zones and keep-out areas are polygons given as strings ``'x,y; x,y; x,y'`` [m, map
frame] (a ROS parameter cannot be a list of lists); see :func:`parse_polygon` and
:class:`MapConfig`.

Pure numpy (PGM read directly; PNG and other formats through Pillow); no ROS.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from chaos_patrol.config import ConfigError, load_yaml, param

TARGET_KINDS = ('asset', 'door')
MAP_MODES = ('trinary', 'scale', 'raw')


@dataclass(frozen=True)
class Target:
    """A place an intruder may go for (an asset or a door), in the map frame."""

    name: str
    x: float
    y: float
    kind: str = 'asset'


@dataclass(frozen=True)
class MapConfig:
    """Where the patrol area comes from and how far the path keeps from obstacles."""

    yaml_file: str = param('', 'Nav2 map_server YAML of the patrol area (a relative path '
                           'not found from the working directory names a shipped map, e.g. '
                           'office.yaml); empty = the area rectangle, or the map topic when '
                           'use_map_topic is set', read_only=True)
    use_map_topic: bool = param(False, 'wait for a nav_msgs/OccupancyGrid on "map" '
                                '(transient local) instead of reading yaml_file',
                                read_only=True)
    robot_radius_m: float = param(0.15, 'radius of a circle around the robot\'s footprint '
                                  '[m]', low=0.0, high=10.0, read_only=True)
    clearance_m: float = param(0.1, 'extra distance the path keeps from obstacles beyond '
                               'the robot radius [m]', low=0.0, high=10.0, read_only=True)
    patrol_zones: tuple = param([], 'polygons "x,y; x,y; ..." [m]: the patrol stays inside '
                                'their union; empty = all free space', kind=str,
                                read_only=True)
    keep_out: tuple = param([], 'polygons "x,y; x,y; ..." [m] the patrol never enters',
                            kind=str, read_only=True)

    def __post_init__(self):
        for name in ('patrol_zones', 'keep_out'):
            for i, text in enumerate(getattr(self, name)):
                try:
                    parse_polygon(text)
                except ConfigError as exc:
                    raise ConfigError(f'{name}[{i}]: {exc}') from None

    @property
    def inflation_m(self) -> float:
        """Distance the path keeps from the nearest obstacle: radius plus clearance [m]."""
        return self.robot_radius_m + self.clearance_m


def parse_polygon(text: str) -> np.ndarray:
    """Parse ``'x,y; x,y; x,y'`` into an (n, 2) array of at least 3 finite vertices."""
    points = []
    for chunk in str(text).split(';'):
        chunk = chunk.strip()
        if not chunk:
            continue
        parts = [p for p in re.split(r'[,\s]+', chunk) if p]
        try:
            if len(parts) != 2:
                raise ValueError
            points.append((float(parts[0]), float(parts[1])))
        except ValueError:
            raise ConfigError(f'polygon {text!r}: expected "x,y; x,y; x,y", '
                              f'cannot read {chunk!r}') from None
    poly = np.array(points, dtype=float).reshape(-1, 2)
    if len(poly) < 3 or not np.all(np.isfinite(poly)):
        raise ConfigError(f'polygon {text!r}: needs at least 3 finite vertices')
    return poly


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd test of many points (n, 2) against one polygon (m, 2); returns (n,) bool."""
    x, y = points[:, 0], points[:, 1]
    inside = np.zeros(len(points), dtype=bool)
    xj, yj = polygon[-1]
    for xi, yi in polygon:
        crosses = (yi > y) != (yj > y)
        with np.errstate(divide='ignore', invalid='ignore'):
            x_cross = (xj - xi) * (y - yi) / (yj - yi) + xi
        inside ^= crosses & (x < x_cross)
        xj, yj = xi, yi
    return inside


#: Largest grid accepted from a message (2 bytes a cell while it is read) [cells].
MAX_CELLS = 100_000_000


class OccupancyMap:
    """An occupancy grid in the map frame.

    Parameters
    ----------
    occupied : ndarray, shape (rows, cols), bool
        True where a cell is occupied or unknown; row 0 at the origin (lowest y).
    resolution : float
        Cell edge [m].
    origin : (x, y, yaw)
        Pose of the corner of cell (0, 0) in the map frame [m, m, rad].
    targets
        Named targets (:class:`Target`).
    name
        For messages and reports.
    """

    def __init__(self, occupied: np.ndarray, resolution: float, origin=(0.0, 0.0, 0.0),
                 targets: tuple = (), name: str = 'map'):
        occupied = np.asarray(occupied, dtype=bool)
        if occupied.ndim != 2 or min(occupied.shape) < 1:
            raise ConfigError(f'{name}: expected a 2-D grid, got shape {occupied.shape}')
        if not (math.isfinite(resolution) and resolution > 0.0):
            raise ConfigError(f'{name}: resolution must be a positive number, got '
                              f'{resolution!r}')
        origin = tuple(float(v) for v in origin)
        if len(origin) != 3 or not all(math.isfinite(v) for v in origin):
            raise ConfigError(f'{name}: origin must be three finite numbers [x, y, yaw], '
                              f'got {origin!r}')
        self.occupied = occupied
        self.resolution = float(resolution)
        self.origin = origin
        self.targets = tuple(targets)
        self.name = name
        self._cos, self._sin = math.cos(origin[2]), math.sin(origin[2])

    def __repr__(self) -> str:
        rows, cols = self.shape
        return (f'OccupancyMap({self.name!r}, {cols} x {rows} cells of {self.resolution} m, '
                f'origin {self.origin}, {len(self.targets)} targets)')

    # ------------------------------------------------------------------ construction
    @classmethod
    def rectangle(cls, width_m: float, height_m: float, resolution: float = 0.05,
                  name: str = 'rectangle') -> OccupancyMap:
        """An empty ``width_m`` x ``height_m`` area from (0, 0), walled by one cell all round.

        The walls lie just outside the rectangle, so the free cells cover it exactly.
        """
        cols = int(math.ceil(width_m / resolution - 1e-9)) + 2
        rows = int(math.ceil(height_m / resolution - 1e-9)) + 2
        occ = np.zeros((rows, cols), dtype=bool)
        occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
        return cls(occ, resolution, (-resolution, -resolution, 0.0), name=name)

    @classmethod
    def from_grid(cls, width: int, height: int, resolution: float, origin, data,
                  occupied_threshold: int = 65, name: str = 'map') -> OccupancyMap:
        """Build from ``nav_msgs/OccupancyGrid`` fields (data row-major from the origin).

        Values >= ``occupied_threshold`` (0..100) and -1 (unknown) count as occupied, as
        Nav2's costmap does with its default ``lethal``/``unknown`` handling.
        """
        if width * height > MAX_CELLS:
            raise ConfigError(f'{name}: OccupancyGrid of {width} x {height} cells is larger '
                              f'than {MAX_CELLS} cells')
        values = np.asarray(data, dtype=np.int16).reshape(-1)
        if values.size != width * height or width < 1 or height < 1:
            raise ConfigError(f'{name}: OccupancyGrid data has {values.size} cells, expected '
                              f'width x height = {width} x {height}')
        grid = values.reshape(height, width)
        return cls((grid < 0) | (grid >= occupied_threshold), resolution, origin, name=name)

    def to_grid_data(self) -> np.ndarray:
        """The grid as OccupancyGrid data: int8, 100 occupied or unknown, 0 free, (rows*cols,)."""
        return np.where(self.occupied, 100, 0).astype(np.int8).reshape(-1)

    def with_polygons(self, keep_out=(), zones=()) -> OccupancyMap:
        """A copy where keep-out polygons and everything outside the zones are occupied."""
        occ = self.occupied.copy()
        centres = self.cell_centres().reshape(-1, 2)
        for poly in keep_out:
            occ |= points_in_polygon(centres, poly).reshape(occ.shape)
        if len(zones):
            inside = np.zeros(centres.shape[0], dtype=bool)
            for poly in zones:
                inside |= points_in_polygon(centres, poly)
            occ |= ~inside.reshape(occ.shape)
        return OccupancyMap(occ, self.resolution, self.origin, self.targets, self.name)

    # ------------------------------------------------------------------ geometry
    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        return self.occupied.shape

    def world_to_grid(self, xy) -> np.ndarray:
        """Continuous grid coordinates (col, row) [cells] of map-frame points (..., 2)."""
        xy = np.asarray(xy, dtype=float)
        dx, dy = xy[..., 0] - self.origin[0], xy[..., 1] - self.origin[1]
        u = (self._cos * dx + self._sin * dy) / self.resolution
        v = (-self._sin * dx + self._cos * dy) / self.resolution
        return np.stack([u, v], axis=-1)

    def grid_to_world(self, uv) -> np.ndarray:
        """Map-frame points of continuous grid coordinates (col, row) (..., 2)."""
        uv = np.asarray(uv, dtype=float) * self.resolution
        x = self.origin[0] + self._cos * uv[..., 0] - self._sin * uv[..., 1]
        y = self.origin[1] + self._sin * uv[..., 0] + self._cos * uv[..., 1]
        return np.stack([x, y], axis=-1)

    def cell_of(self, xy) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, col, inside) integer cell indices of points (...,2); outside cells clipped."""
        uv = np.floor(self.world_to_grid(xy)).astype(np.int64)
        rows, cols = self.shape
        inside = (uv[..., 0] >= 0) & (uv[..., 0] < cols) & (uv[..., 1] >= 0) & \
            (uv[..., 1] < rows)
        return np.clip(uv[..., 1], 0, rows - 1), np.clip(uv[..., 0], 0, cols - 1), inside

    def occupied_at(self, xy) -> np.ndarray:
        """True where points (..., 2) fall on an occupied cell or outside the map."""
        r, c, inside = self.cell_of(xy)
        return self.occupied[r, c] | ~inside

    def cell_centres(self) -> np.ndarray:
        """Map-frame centres of all cells, (rows, cols, 2)."""
        rows, cols = self.shape
        u, v = np.meshgrid(np.arange(cols) + 0.5, np.arange(rows) + 0.5)
        return self.grid_to_world(np.stack([u, v], axis=-1))

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the map's extent in the map frame [m]."""
        rows, cols = self.shape
        corners = self.grid_to_world(np.array([[0, 0], [cols, 0], [0, rows], [cols, rows]]))
        return (float(corners[:, 0].min()), float(corners[:, 1].min()),
                float(corners[:, 0].max()), float(corners[:, 1].max()))

    def footprint_hits(self, xy, radius_m: float) -> bool:
        """True if a disc of ``radius_m`` at ``xy`` touches an occupied cell (or leaves the map).

        Exact for the square cells: the distance from the centre to each nearby occupied
        square is compared with the radius.
        """
        uv = self.world_to_grid(np.asarray(xy, dtype=float))
        rad = radius_m / self.resolution
        rows, cols = self.shape
        c0, c1 = int(math.floor(uv[0] - rad)), int(math.floor(uv[0] + rad))
        r0, r1 = int(math.floor(uv[1] - rad)), int(math.floor(uv[1] + rad))
        if c0 < 0 or r0 < 0 or c1 >= cols or r1 >= rows:
            return True
        window = self.occupied[r0:r1 + 1, c0:c1 + 1]
        if not window.any():
            return False
        rr, cc = np.nonzero(window)
        du = np.maximum(np.maximum(c0 + cc - uv[0], uv[0] - (c0 + cc + 1)), 0.0)
        dv = np.maximum(np.maximum(r0 + rr - uv[1], uv[1] - (r0 + rr + 1)), 0.0)
        return bool(np.any(du * du + dv * dv < rad * rad))


# ---------------------------------------------------------------------- map_server files
def read_pgm(path: Path) -> np.ndarray:
    """Read a binary (P5) or ASCII (P2) PGM into a (rows, cols) array scaled to 0..255."""
    data = path.read_bytes()
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        m = re.compile(rb'\s*(#[^\n]*\n\s*)*(\S+)').match(data, pos)
        if m is None:
            raise ConfigError(f'{path}: truncated PGM header')
        tokens.append(m.group(2))
        pos = m.end()
    magic = tokens[0]
    try:
        cols, rows, maxval = (int(t) for t in tokens[1:4])
    except ValueError:
        raise ConfigError(f'{path}: bad PGM header {tokens!r}') from None
    if magic not in (b'P5', b'P2') or cols < 1 or rows < 1 or not 0 < maxval < 65536:
        raise ConfigError(f'{path}: not a greyscale PGM (P5/P2) image')
    if magic == b'P5':
        dtype = np.uint8 if maxval < 256 else np.dtype('>u2')
        raw = np.frombuffer(data, dtype=dtype, count=rows * cols, offset=pos + 1) \
            if len(data) >= pos + 1 + rows * cols * np.dtype(dtype).itemsize else None
    else:
        raw = np.array(data[pos:].split(), dtype=np.int64)
        raw = raw[:rows * cols] if raw.size >= rows * cols else None
    if raw is None:
        raise ConfigError(f'{path}: PGM pixel data shorter than {cols} x {rows}')
    return raw.reshape(rows, cols).astype(float) * (255.0 / maxval)


def read_image(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Grey level 0..255 (rows, cols) of a map image and its alpha (or None).

    Colour images are averaged over their channels, as map_server does.
    """
    if path.suffix.lower() in ('.pgm', '.pnm'):
        return read_pgm(path), None
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow ships with matplotlib
        raise ConfigError(f'{path}: reading {path.suffix} maps needs Pillow') from None
    try:
        with Image.open(path) as img:
            img.load()
            alpha = None
            if img.mode in ('RGBA', 'LA', 'PA') or 'transparency' in img.info:
                rgba = np.asarray(img.convert('RGBA'), dtype=float)
                alpha = rgba[..., 3]
                grey = rgba[..., :3].mean(axis=-1)
            elif img.mode in ('I;16', 'I;16B', 'I'):
                arr = np.asarray(img, dtype=float)
                grey = arr * (255.0 / max(float(arr.max()), 255.0))
            else:
                grey = np.asarray(img.convert('RGB'), dtype=float).mean(axis=-1)
    except OSError as exc:
        raise ConfigError(f'{path}: cannot read the map image ({exc})') from None
    return grey, alpha


def _number(meta: dict, key: str, where: Path, default=None) -> float:
    value = meta.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value):
        raise ConfigError(f'{where}: {key}: expected a number, got {value!r}')
    return float(value)


def parse_targets(raw, where: str) -> tuple[Target, ...]:
    """Validate the ``targets`` list of a map YAML (see the module docstring)."""
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise ConfigError(f'{where}: targets: expected a list of {{name, x, y, kind}}')
    out, names = [], set()
    for i, item in enumerate(raw):
        if not isinstance(item, dict) or set(item) - {'name', 'x', 'y', 'kind'} or \
                not {'name', 'x', 'y'} <= set(item):
            raise ConfigError(f'{where}: targets[{i}]: expected {{name, x, y, kind}}, got '
                              f'{item!r}')
        name, kind = str(item['name']), item.get('kind', 'asset')
        if name in names:
            raise ConfigError(f'{where}: targets[{i}]: duplicate name {name!r}')
        if kind not in TARGET_KINDS:
            raise ConfigError(f'{where}: targets[{i}].kind: {kind!r} is not one of '
                              f'{list(TARGET_KINDS)}')
        x, y = (_number(item, k, Path(f'{where}: targets[{i}]')) for k in ('x', 'y'))
        names.add(name)
        out.append(Target(name, x, y, kind))
    return tuple(out)


def shipped_map_dirs() -> list[Path]:
    """Where the package's own maps live: share/chaos_patrol/config/maps under each prefix of
    AMENT_PREFIX_PATH (where ament_index_python looks; no ROS import, so this module stays
    pure), then the source tree."""
    dirs = [Path(prefix) / 'share' / 'chaos_patrol' / 'config' / 'maps'
            for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if prefix]
    dirs.append(Path(__file__).resolve().parents[1] / 'config' / 'maps')
    return dirs


def resolve_map_file(name: str | Path) -> Path:
    """The map YAML ``name``: as given (``~`` expanded, relative to the working directory),
    else a map shipped in the package's config/maps (``office.yaml`` or just ``office``)."""
    path = Path(name).expanduser()
    if path.is_file():
        return path
    if not path.is_absolute():
        for folder in shipped_map_dirs():
            for candidate in (folder / path, folder / path.with_suffix('.yaml'),
                              folder / path.name, folder / (path.name + '.yaml')):
                if candidate.is_file():
                    return candidate
    raise ConfigError(f'map {str(name)!r}: no such file (nor a shipped map in '
                      f'{[str(d) for d in shipped_map_dirs()]})')


def load_map(yaml_path: str | Path) -> OccupancyMap:
    """Load a Nav2 map_server map (YAML + image) as map_server interprets it.

    Occupancy of a pixel with grey level p (0..255, the mean of its colour channels) is
    ``occ = 1 - p / 255`` (``p / 255`` with ``negate``); ``occ > occupied_thresh`` is
    occupied, ``occ < free_thresh`` free, anything else unknown in ``trinary`` mode (the
    default; an alpha channel is averaged in with the colours, as map_server does). In
    ``scale`` mode the in-between cells get the cost ``rint(100 (occ - free) / (occupied -
    free))`` and a transparent pixel is unknown; in ``raw`` mode the pixel is the cost
    (above 100 unknown). A cost of 65 or more counts as occupied (Nav2's costmap default),
    and unknown counts as occupied.
    """
    yaml_path = resolve_map_file(yaml_path)
    meta = load_yaml(yaml_path)
    image = meta.get('image')
    if not isinstance(image, str) or not image:
        raise ConfigError(f'{yaml_path}: image: expected the image file name')
    image_path = Path(image).expanduser()
    if not image_path.is_absolute():
        image_path = yaml_path.parent / image_path
    if not image_path.exists():
        raise ConfigError(f'{yaml_path}: image {image!r} not found (looked for {image_path})')
    resolution = _number(meta, 'resolution', yaml_path)
    if resolution <= 0.0:
        raise ConfigError(f'{yaml_path}: resolution: must be > 0, got {resolution}')
    origin = meta.get('origin', [0.0, 0.0, 0.0])
    if not isinstance(origin, list) or len(origin) != 3:
        raise ConfigError(f'{yaml_path}: origin: expected [x, y, yaw], got {origin!r}')
    origin = tuple(_number({'o': v}, 'o', yaml_path) for v in origin)
    negate = meta.get('negate', 0)
    if negate not in (0, 1, True, False):
        raise ConfigError(f'{yaml_path}: negate: expected 0 or 1, got {negate!r}')
    occ_th = _number(meta, 'occupied_thresh', yaml_path, 0.65)
    free_th = _number(meta, 'free_thresh', yaml_path, 0.25)
    if not 0.0 <= free_th <= occ_th <= 1.0:
        raise ConfigError(f'{yaml_path}: need 0 <= free_thresh ({free_th}) <= '
                          f'occupied_thresh ({occ_th}) <= 1')
    mode = meta.get('mode', 'trinary')
    if mode not in MAP_MODES:
        raise ConfigError(f'{yaml_path}: mode: {mode!r} is not one of {list(MAP_MODES)}')
    grey, alpha = read_image(image_path)
    if alpha is not None and mode == 'trinary':
        # map_server averages the (usual-sense) alpha in with the colour channels here
        grey = (3.0 * grey + alpha) / 4.0
    shade = grey / 255.0
    if mode == 'raw':
        value = np.rint(grey)
        occupied = (value >= 65.0) | (value > 100.0)
    else:
        occ = shade if negate else 1.0 - shade
        occupied = occ > occ_th
        between = ~occupied & ~(occ < free_th)
        if mode == 'trinary':
            occupied |= between
        else:  # scale: cost rint(100 (occ - free) / (occupied - free)), lethal from 65
            span = max(occ_th - free_th, 1e-12)
            occupied |= between & (np.rint(100.0 * (occ - free_th) / span) >= 65.0)
            if alpha is not None:
                occupied |= alpha < 255.0
    targets = parse_targets(meta.get('targets'), str(yaml_path))
    return OccupancyMap(np.flipud(occupied), resolution, origin, targets,
                        name=yaml_path.stem)


def write_pgm(path: Path, grey: np.ndarray) -> None:
    """Write a (rows, cols) uint8 image as binary PGM (row 0 = top of the image)."""
    grey = np.asarray(grey, dtype=np.uint8)
    rows, cols = grey.shape
    path.write_bytes(f'P5\n{cols} {rows}\n255\n'.encode() + grey.tobytes())


def save_map(grid: OccupancyMap, yaml_path: str | Path, free_value: int = 254,
             occupied_value: int = 0) -> None:
    """Write ``grid`` as a map_server map: ``<stem>.pgm`` next to ``yaml_path``.

    The YAML uses map_server's defaults (negate 0, thresholds 0.65/0.25) and lists the
    targets.
    """
    import yaml

    yaml_path = Path(yaml_path)
    image = yaml_path.with_suffix('.pgm')
    grey = np.where(grid.occupied, occupied_value, free_value).astype(np.uint8)
    write_pgm(image, np.flipud(grey))
    meta = {'image': image.name, 'mode': 'trinary', 'resolution': grid.resolution,
            'origin': [float(v) for v in grid.origin], 'negate': 0,
            'occupied_thresh': 0.65, 'free_thresh': 0.25}
    if grid.targets:
        meta['targets'] = [{'name': t.name, 'x': t.x, 'y': t.y, 'kind': t.kind}
                           for t in grid.targets]
    yaml_path.write_text(yaml.safe_dump(meta, sort_keys=False, default_flow_style=None))
