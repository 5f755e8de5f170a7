"""Procedural apartments: floor plans, furniture, materials and lights, and their MJCF.

An apartment is generated from two ``numpy.random.Generator`` streams: the layout (rooms,
doors, where furniture stands) and the look, drawn from a named visual style (``styles``):
materials with procedural textures (``textures``), pictures, books on shelves, clutter on
tables and cabinets, rugs, pillows, lights. The same seeds give the same apartment; another
style gives the same layout with another look. The floor plan is a binary space partition of
a rectangle into rooms (thin ones act as corridors); each partition wall gets one door, and
later walls keep clear of earlier doors, so every room is reachable. Furniture stands against
walls or in the middle of rooms, never in front of a door. Everything is an axis-aligned box,
so the agent's collision test is exact and cheap (``footprints``: dressing lies within the
furniture's footprint and does not block); the MJCF is plain geoms whose materials name texture
files, which ``to_mjcf`` hands over with it (``MjcfScene``). Textures map in metres: a tiled
texture repeats every ``Material.tile`` metres whatever the size of the box.

Coordinates: ``map`` frame, metres, z up; the floor is z = 0.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, field

import numpy as np

from .styles import STYLES, Style, kelvin_to_rgb

WALL_THICKNESS = 0.1
WALL_HEIGHT = 2.6
DOOR_HEIGHT = 2.05
AGENT_HEIGHT = 0.88
MIN_ROOM = 2.2
FURNITURE_KINDS = ("table", "shelf", "bed", "sofa", "box", "chair", "cabinet")


@dataclass(frozen=True)
class Box:
    """An axis-aligned box: centre and half sizes (x, y, z), a material name.

    ``solid`` boxes block the agent: those whose bottom is below the agent's height.
    """

    center: tuple[float, float, float]
    half: tuple[float, float, float]
    material: str
    solid: bool = True


Color = tuple[float, float, float]


@dataclass(frozen=True)
class Material:
    """A MuJoCo material with a procedural texture (``textures.texture_image``).

    ``tile`` is the size in metres of one repeat of a 2d texture on the surface (the scale the
    texture is drawn for); 0, and every cube texture, maps once over each face (pictures, rugs,
    book rows, furniture). ``kind`` "2d" textures map onto a
    box's local x-y faces: ``vertical`` ones (walls, pictures, books) are turned by ``to_mjcf``
    so that those are the box's largest vertical faces; "cube" maps every face of chunky
    furniture and clutter.
    """

    name: str
    family: str
    colors: tuple[Color, ...]
    seed: int
    tile: float = 1.0
    kind: str = "2d"
    vertical: bool = False
    size: int = 256
    # No specular light and no headlight diffuse: shading is then view-independent, like
    # the baked lighting of Habitat's scanned apartments, so colours agree between frames.
    specular: float = 0.0

    @property
    def texture_file(self) -> str:
        return f"{self.name}.png"

    def image(self):
        """The texture, ``uint8 (size, size, 3)`` (cached)."""
        from .textures import texture_image

        return texture_image(self.family, self.colors, self.seed, self.size)


@dataclass(frozen=True)
class Light:
    pos: tuple[float, float, float]
    diffuse: tuple[float, float, float]


@dataclass(frozen=True)
class Room:
    """A room's interior rectangle (x0, y0, x1, y1)."""

    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def depth(self) -> float:
        return self.y1 - self.y0


@dataclass(frozen=True)
class Door:
    """A gap in a wall: the wall's axis ("x" walls run along x), its line and the gap's span."""

    axis: str
    line: float
    lo: float
    hi: float

    @property
    def center(self) -> tuple[float, float]:
        mid = (self.lo + self.hi) / 2.0
        return (mid, self.line) if self.axis == "x" else (self.line, mid)


@dataclass(frozen=True, eq=False)
class Apartment:
    """One generated apartment: geometry, look and lights."""

    id: str
    size: tuple[float, float]
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]
    boxes: tuple[Box, ...]
    materials: tuple[Material, ...]
    lights: tuple[Light, ...]
    ambient: tuple[float, float, float]
    furniture: tuple[str, ...] = field(default=())
    style: str = ""

    @property
    def footprints(self) -> np.ndarray:
        """The obstacles the agent collides with, ``(N, 4)`` rows of (cx, cy, hx, hy)."""
        rows = [(b.center[0], b.center[1], b.half[0], b.half[1]) for b in self.boxes if b.solid]
        return np.asarray(rows, dtype=np.float64).reshape(-1, 4)


def _color(rng: np.random.Generator, hues, sat, val) -> Color:
    """A colour drawn from one of the hue ranges ``hues`` with saturation and value ranges."""
    lo, hi = hues[int(rng.integers(len(hues)))]
    r, g, b = colorsys.hsv_to_rgb(float(rng.uniform(lo, hi)) % 1.0, rng.uniform(*sat), rng.uniform(*val))
    return (round(r, 3), round(g, 3), round(b, 3))


def _darker(color: Color, factor: float) -> Color:
    return tuple(round(c * factor, 3) for c in color)


def _contrasting(base: Color, accent: Color) -> Color:
    """``accent``'s hue and saturation at a value well off ``base``'s (a print that shows)."""
    h, s, _ = colorsys.rgb_to_hsv(*accent)
    v = colorsys.rgb_to_hsv(*base)[2]
    r, g, b = colorsys.hsv_to_rgb(h, s, v * 0.55 if v > 0.5 else min(1.0, v * 1.7 + 0.15))
    return (round(r, 3), round(g, 3), round(b, 3))


# Metres per repeat of each tiled family, as (wall, floor, furniture) surfaces use them, and the
# texture size in pixels: about 250-500 texels per metre, finer than a pixel at 1 m.
_TILE = {"plaster": 1.6, "concrete": 2.0, "brick": 1.1, "stripes": 1.0, "damask": 0.9, "wood": 0.8,
         "planks": 1.6, "parquet": 1.2, "tiles": 1.0, "fabric": 1.0, "laminate": 1.2}


def _materials(rng: np.random.Generator, look: Style) -> dict[str, list[Material]]:
    """An apartment's materials, drawn from its style: every surface's texture family, colours
    and seed."""
    out: dict[str, list[Material]] = {k: [] for k in (
        "wall", "floor", "ceiling", "trim", "picture", "furniture", "upholstery", "rug", "books", "clutter")}

    def seed() -> int:
        return int(rng.integers(2**31))

    def accent() -> Color:
        return _color(rng, look.accent_hues, look.accent_sat, look.accent_val)

    for i in range(3):
        fam = str(rng.choice(look.walls))
        c = _color(rng, look.wall_hues, look.wall_sat, look.wall_val)
        if fam in ("stripes", "damask"):
            colors = (c, _contrasting(c, accent()))
        elif fam == "brick":  # brick is brick-coloured whatever the palette; mortar grey
            colors = (_color(rng, ((0.0, 0.06),), (0.45, 0.7), (0.35, 0.6)), (0.7, 0.68, 0.64))
        else:
            colors = (c, _darker(c, 0.8))
        out["wall"].append(Material(f"wall{i}", fam, colors, seed(), _TILE[fam], "2d", vertical=True, size=256))
    for i in range(3):
        fam = str(rng.choice(look.floors))
        c = _color(rng, look.floor_hues, look.floor_sat, look.floor_val)
        colors = (c, _darker(c, 0.55)) if fam in ("planks", "parquet") else (c, accent(), _darker(c, 0.7))
        tile = _TILE[fam] if fam != "tiles" else float(rng.choice([0.6, 1.0, 1.2]))
        out["floor"].append(Material(f"floor{i}", fam, colors, seed(), tile, "2d", size=256))
    white = _color(rng, ((0.08, 0.14),), (0.0, 0.06), (0.85, 0.97))
    out["ceiling"].append(Material("ceiling0", "plaster", (white,), seed(), 2.0, "2d", size=256))
    out["trim"].append(Material("trim0", "laminate", (_color(rng, look.wall_hues, (0.0, 0.1), (0.6, 0.95)),),
                                seed(), 1.2, "2d", vertical=True, size=128))
    for i in range(5):
        fam = str(rng.choice(look.art))
        out["picture"].append(Material(f"picture{i}", fam, (accent(), accent(), accent(), _color(
            rng, ((0.05, 0.1),), (0.3, 0.6), (0.2, 0.5))), seed(), 0.0, "2d", vertical=True, size=128))
    for i in range(4):
        fam = str(rng.choice(look.furniture))
        c = _color(rng, ((0.06, 0.11),), (0.3, 0.6), (0.3, 0.8)) if fam == "wood" else accent()
        out["furniture"].append(Material(f"furniture{i}", fam, (c, _darker(c, 0.6)), seed(), _TILE[fam], "cube",
                                         size=256))
    for i in range(2):
        fam = str(rng.choice(look.upholstery))
        c = accent()
        out["upholstery"].append(Material(f"upholstery{i}", fam, (c, _darker(c, 0.75)), seed(), _TILE[fam], "cube",
                                          size=256))
    for i in range(2):
        out["rug"].append(Material(f"rug{i}", "rug", (accent(), accent(), accent()), seed(), 0.0, "2d", size=256))
    for i in range(2):
        out["books"].append(Material(f"books{i}", "books", tuple(accent() for _ in range(5)), seed(), 0.0, "2d",
                                     vertical=True, size=256))
    for i in range(3):
        out["clutter"].append(Material(f"clutter{i}", "clutter", (accent(), accent(), accent()), seed(), 0.0, "cube",
                                       size=128))
    return out


def _generator1_draws(rng: np.random.Generator, walls, doors: list[Door], width: float, depth: float,
                      rooms: list[Room]) -> None:
    """Draw from the layout stream what generator 1 drew between the floor plan and the
    furniture (its builtin materials, wall materials, pictures, floors), and discard it: the
    layout of every (seed, index) stays generator 1's, so floor plans, furniture, walks,
    collisions and splits are the same as before; the look now comes from its own stream."""
    rng.uniform(0.0, 1.0, size=4)
    for n_builtins, mark_p, count in ((3, 0.8, 3), (3, 0.7, 3), (2, 0.5, 1), (2, 0.9, 4), (3, 0.6, 5)):
        for _ in range(count):
            rng.integers(4)
            rng.choice(n_builtins)
            for _colour in range(2):
                if _colour:
                    rng.uniform(-0.1, 0.1)
                rng.normal(0.0, 0.05), rng.uniform(), rng.uniform()
            if rng.uniform() < mark_p:
                rng.choice(3)
            rng.normal(0.0, 0.05), rng.uniform(), rng.uniform()
            rng.uniform(), rng.uniform()

    def pictures(lo, hi, gaps, sides):
        for a, b in _wall_pieces(lo, hi, gaps):
            for _ in sides:
                for _ in range(int(rng.integers(0, 1 + int((b - a) / 1.5)))):
                    pw, _ = rng.uniform(0.3, 0.9), rng.uniform(0.3, 0.7)
                    if b - a < pw + 0.2:
                        continue
                    rng.uniform(), rng.uniform(), rng.integers(4)

    for axis, line, lo, hi in walls:
        gaps = [d for d in doors if d.axis == axis and d.line == line and lo <= d.lo and d.hi <= hi]
        rng.integers(3)
        pictures(lo, hi, gaps, (-1, 1))
    for lo, hi in ((0.0, width), (0.0, width), (0.0, depth), (0.0, depth)):
        pictures(lo, hi, [], (1,))
    for _ in rooms:
        rng.integers(3)


def _split_rooms(rng: np.random.Generator, width: float, depth: float,
                 target: int) -> tuple[list[Room], list[Door], list[tuple]]:
    """Binary space partition: rooms, the doors of the partition walls, and the walls."""
    rooms = [Room(0.0, 0.0, width, depth)]
    doors: list[Door] = []
    walls: list[tuple[str, float, float, float]] = []  # (axis, line, lo, hi)
    attempts = 0
    while len(rooms) < target and attempts < 200:
        attempts += 1
        areas = np.array([r.width * r.depth for r in rooms])
        idx = int(rng.choice(len(rooms), p=areas / areas.sum()))
        room = rooms[idx]
        vertical = room.width > room.depth if abs(room.width - room.depth) > 0.5 else bool(rng.uniform() < 0.5)
        lo, hi = (room.x0, room.x1) if vertical else (room.y0, room.y1)
        if hi - lo < 2 * MIN_ROOM * 0.75:
            continue
        # Thin strips become corridors now and then.
        if rng.uniform() < 0.2 and hi - lo > MIN_ROOM + 1.6:
            cut = lo + rng.uniform(1.3, 1.6) if rng.uniform() < 0.5 else hi - rng.uniform(1.3, 1.6)
        else:
            cut = rng.uniform(lo + MIN_ROOM * 0.75, hi - MIN_ROOM * 0.75)
        # Keep clear of earlier doors that end on this line.
        span = (room.y0, room.y1) if vertical else (room.x0, room.x1)
        blocked = any(
            d.axis == ("x" if vertical else "y") and d.line in (span[0], span[1]) and d.lo - 0.3 < cut < d.hi + 0.3
            for d in doors
        )
        if blocked:
            continue
        door_w = rng.uniform(0.75, 1.0)
        a, b = span
        if b - a < door_w + 0.4:
            continue
        start = rng.uniform(a + 0.2, b - 0.2 - door_w)
        axis = "y" if vertical else "x"  # a vertical cut is a wall running along y
        doors.append(Door(axis, float(cut), float(start), float(start + door_w)))
        walls.append((axis, float(cut), float(a), float(b)))
        if vertical:
            rooms[idx:idx + 1] = [Room(room.x0, room.y0, cut, room.y1), Room(cut, room.y0, room.x1, room.y1)]
        else:
            rooms[idx:idx + 1] = [Room(room.x0, room.y0, room.x1, cut), Room(room.x0, cut, room.x1, room.y1)]
    return rooms, doors, walls


def _wall_boxes(axis: str, line: float, lo: float, hi: float, gaps: list[Door], material: str) -> list[Box]:
    """A wall from lo to hi along ``axis`` at ``line``, cut by door gaps (with lintels above)."""
    boxes = []
    t = WALL_THICKNESS / 2.0
    pieces = []
    cursor = lo
    for d in sorted(gaps, key=lambda d: d.lo):
        pieces.append((cursor, d.lo))
        cursor = d.hi
        lint_h = (WALL_HEIGHT - DOOR_HEIGHT) / 2.0
        mid, half = (d.lo + d.hi) / 2.0, (d.hi - d.lo) / 2.0
        c = (mid, line) if axis == "x" else (line, mid)
        h = (half, t) if axis == "x" else (t, half)
        boxes.append(Box((c[0], c[1], DOOR_HEIGHT + lint_h), (h[0], h[1], lint_h), material, solid=False))
    pieces.append((cursor, hi))
    for a, b in pieces:
        if b - a < 1e-3:
            continue
        mid, half = (a + b) / 2.0, (b - a) / 2.0 + t  # overlap the corners
        c = (mid, line) if axis == "x" else (line, mid)
        h = (half, t) if axis == "x" else (t, half)
        boxes.append(Box((c[0], c[1], WALL_HEIGHT / 2.0), (h[0], h[1], WALL_HEIGHT / 2.0), material))
    return boxes


def _wall_pieces(lo: float, hi: float, gaps: list[Door]) -> list[tuple[float, float]]:
    """The stretches of a wall from ``lo`` to ``hi`` between its doors, 0.3 m long at least."""
    pieces, cursor = [], lo
    for d in sorted(gaps, key=lambda d: d.lo):
        pieces.append((cursor, d.lo))
        cursor = d.hi
    pieces.append((cursor, hi))
    return [(a, b) for a, b in pieces if b - a >= 0.3]


def _decorations(rng, axis: str, line: float, lo: float, hi: float, gaps: list[Door], sides: tuple[int, ...],
                 pictures: list[Material], trim: str, density: float) -> list[Box]:
    """Baseboards and pictures (``density`` per metre of wall, expected) on the given sides
    (+1 / -1) of a wall: detail for the odometry to see."""
    boxes = []
    t = WALL_THICKNESS / 2.0
    for a, b in _wall_pieces(lo, hi, gaps):
        for side in sides:
            off = line + side * (t + 0.01)
            mid, half = (a + b) / 2.0, (b - a) / 2.0
            c = (mid, off) if axis == "x" else (off, mid)
            h = (half, 0.01) if axis == "x" else (0.01, half)
            boxes.append(Box((c[0], c[1], 0.05), (h[0], h[1], 0.05), trim))
            for _ in range(int(rng.poisson(density * (b - a)))):
                pw, ph = rng.uniform(0.3, 0.9), rng.uniform(0.3, 0.7)
                if b - a < pw + 0.2:
                    continue
                pc = rng.uniform(a + pw / 2 + 0.1, b - pw / 2 - 0.1)
                z = rng.uniform(1.0 + ph / 2, 1.9 - ph / 2 + 0.3)
                c = (pc, off) if axis == "x" else (off, pc)
                h = (pw / 2, 0.01) if axis == "x" else (0.01, pw / 2)
                mat = pictures[int(rng.integers(len(pictures)))].name
                boxes.append(Box((c[0], c[1], z), (h[0], h[1], ph / 2), mat, solid=False))
    return boxes


def _furniture(kind: str, x: float, y: float, sx: float, sy: float, along_x: bool, mat: str, mat2: str) -> list[Box]:
    """The boxes of one piece of furniture with footprint centre (x, y), size (sx, sy)."""
    hx, hy = sx / 2.0, sy / 2.0
    boxes: list[Box] = []
    if kind == "table":
        top_z, th = 0.74, 0.03
        boxes.append(Box((x, y, top_z), (hx, hy, th), mat))
        leg = 0.03
        for ex in (-1, 1):
            for ey in (-1, 1):
                boxes.append(Box((x + ex * (hx - leg), y + ey * (hy - leg), (top_z - th) / 2.0),
                                 (leg, leg, (top_z - th) / 2.0), mat2))
    elif kind == "chair":
        seat_z = 0.45
        boxes.append(Box((x, y, seat_z), (hx, hy, 0.025), mat))
        leg = 0.02
        for ex in (-1, 1):
            for ey in (-1, 1):
                boxes.append(Box((x + ex * (hx - leg), y + ey * (hy - leg), seat_z / 2.0), (leg, leg, seat_z / 2.0), mat2))
        if along_x:
            boxes.append(Box((x, y + hy - 0.02, 0.7), (hx, 0.02, 0.25), mat))
        else:
            boxes.append(Box((x + hx - 0.02, y, 0.7), (0.02, hy, 0.25), mat))
    elif kind == "shelf":
        height = 1.8
        # Two side panels and boards: the gaps between boards show what is behind.
        if along_x:
            for e in (-1, 1):
                boxes.append(Box((x + e * (hx - 0.02), y, height / 2.0), (0.02, hy, height / 2.0), mat))
            boxes.append(Box((x, y + hy - 0.01, height / 2.0), (hx, 0.01, height / 2.0), mat2))
        else:
            for e in (-1, 1):
                boxes.append(Box((x, y + e * (hy - 0.02), height / 2.0), (hx, 0.02, height / 2.0), mat))
            boxes.append(Box((x + hx - 0.01, y, height / 2.0), (0.01, hy, height / 2.0), mat2))
        for z in np.linspace(0.05, height - 0.02, 5):
            boxes.append(Box((x, y, float(z)), (hx, hy, 0.015), mat))
    elif kind == "bed":
        boxes.append(Box((x, y, 0.25), (hx, hy, 0.25), mat))
        boxes.append(Box((x, y, 0.55), (hx * 0.95, hy * 0.95, 0.05), mat2))
        if along_x:
            boxes.append(Box((x - hx + 0.04, y, 0.55), (0.04, hy, 0.55), mat))
        else:
            boxes.append(Box((x, y - hy + 0.04, 0.55), (hx, 0.04, 0.55), mat))
    elif kind == "sofa":
        boxes.append(Box((x, y, 0.22), (hx, hy, 0.22), mat))
        if along_x:
            boxes.append(Box((x, y + hy - 0.1, 0.6), (hx, 0.1, 0.18), mat))
            for e in (-1, 1):
                boxes.append(Box((x + e * (hx - 0.08), y, 0.55), (0.08, hy, 0.12), mat2))
        else:
            boxes.append(Box((x + hx - 0.1, y, 0.6), (0.1, hy, 0.18), mat))
            for e in (-1, 1):
                boxes.append(Box((x, y + e * (hy - 0.08), 0.55), (hx, 0.08, 0.12), mat2))
    elif kind == "cabinet":
        boxes.append(Box((x, y, 0.45), (hx, hy, 0.45), mat))
        # A wall cabinet above: visible, but the agent passes under it.
        boxes.append(Box((x, y, 1.7), (hx, hy, 0.3), mat2, solid=False))
    else:  # box: a stack of boxes
        h1 = 0.3
        boxes.append(Box((x, y, h1), (hx, hy, h1), mat))
        boxes.append(Box((x, y, 2 * h1 + 0.2), (hx * 0.7, hy * 0.6, 0.2), mat2))
    return boxes


_SIZES = {  # (long side, short side) ranges in metres
    "table": ((0.9, 1.6), (0.6, 0.9)),
    "chair": ((0.4, 0.5), (0.4, 0.5)),
    "shelf": ((0.8, 1.6), (0.3, 0.45)),
    "bed": ((1.9, 2.1), (0.9, 1.6)),
    "sofa": ((1.5, 2.2), (0.8, 0.95)),
    "box": ((0.4, 0.8), (0.4, 0.7)),
    "cabinet": ((0.6, 1.2), (0.4, 0.6)),
}


@dataclass(frozen=True)
class Placement:
    """A piece of furniture: its kind, footprint centre and size, and orientation."""

    kind: str
    x: float
    y: float
    sx: float
    sy: float
    along_x: bool


def _place_furniture(rng, room: Room, doors: list[Door], taken: list[tuple]) -> list[Placement]:
    """Where furniture stands in ``room`` (from the layout stream: the look does not move it)."""
    placed: list[Placement] = []
    n = int(rng.integers(1, 4 + int(room.width * room.depth > 10)))
    for _ in range(n * 6):
        if len(placed) >= n:
            break
        kind = str(rng.choice(FURNITURE_KINDS))
        long, short = rng.uniform(*_SIZES[kind][0]), rng.uniform(*_SIZES[kind][1])
        along_x = bool(rng.uniform() < 0.5)
        sx, sy = (long, short) if along_x else (short, long)
        m = 0.05 + WALL_THICKNESS / 2.0
        if sx > room.width - 2 * m - 0.6 or sy > room.depth - 2 * m - 0.6:
            continue
        if kind in ("table", "chair", "box") and rng.uniform() < 0.6:  # in the open
            x = rng.uniform(room.x0 + m + sx / 2 + 0.5, room.x1 - m - sx / 2 - 0.5) if room.width - 2 * m - sx > 1.0 else None
            y = rng.uniform(room.y0 + m + sy / 2 + 0.5, room.y1 - m - sy / 2 - 0.5) if room.depth - 2 * m - sy > 1.0 else None
            if x is None or y is None:
                continue
        else:  # against a wall
            side = int(rng.integers(4))
            if side in (0, 1):
                x = rng.uniform(room.x0 + m + sx / 2, room.x1 - m - sx / 2)
                y = room.y0 + m + sy / 2 if side == 0 else room.y1 - m - sy / 2
            else:
                y = rng.uniform(room.y0 + m + sy / 2, room.y1 - m - sy / 2)
                x = room.x0 + m + sx / 2 if side == 2 else room.x1 - m - sx / 2
        rect = (x - sx / 2, y - sy / 2, x + sx / 2, y + sy / 2)
        # Doors keep a clear square of 1 m on both sides; pieces keep 0.55 m apart so the
        # agent (0.36 m wide) can pass between them.
        clear = [(cx - 1.0, cy - 1.0, cx + 1.0, cy + 1.0) for cx, cy in (d.center for d in doors)]
        near = [(a - 0.55, b - 0.55, c + 0.55, e + 0.55) for a, b, c, e in taken]
        if any(rect[0] < r[2] and rect[2] > r[0] and rect[1] < r[3] and rect[3] > r[1] for r in clear + near):
            continue
        taken.append(rect)
        rng.choice(5, size=2, replace=False)  # generator 1 drew the piece's materials here
        placed.append(Placement(kind, float(x), float(y), float(sx), float(sy), along_x))
    return placed


TABLE_TOP = 0.77
CABINET_TOP = 0.9
SHELF_HEIGHT = 1.8
SHELF_BOARDS = tuple(float(z) for z in np.linspace(0.05, SHELF_HEIGHT - 0.02, 5))  # centres, 0.015 half-thick


def _books(rng, p: Placement, mats: list[Material]) -> list[Box]:
    """Rows of books on a shelf's lower boards, against its back, spines to the room."""
    boxes = []
    long_half = (p.sx if p.along_x else p.sy) / 2.0 - 0.045
    short = p.sy if p.along_x else p.sx
    for z in SHELF_BOARDS[:-1]:
        if rng.uniform() < 0.15:
            continue  # an empty board
        fill = float(rng.uniform(0.5, 1.0)) * long_half
        offset = float(rng.uniform(-1.0, 1.0)) * (long_half - fill)
        h = float(rng.uniform(0.18, 0.34)) / 2.0
        d = float(rng.uniform(0.14, max(0.15, 0.8 * short - 0.04))) / 2.0
        back = (p.y + p.sy / 2.0 - 0.02 - d) if p.along_x else (p.x + p.sx / 2.0 - 0.02 - d)
        zc = z + 0.015 + h
        mat = mats[int(rng.integers(len(mats)))].name
        if p.along_x:
            boxes.append(Box((p.x + offset, back, zc), (fill, d, h), mat, solid=False))
        else:
            boxes.append(Box((back, p.y + offset, zc), (d, fill, h), mat, solid=False))
    return boxes


def _clutter(rng, surface: tuple[float, float, float, float, float], count: float, mats: list[Material],
             max_height: float = 0.3) -> list[Box]:
    """Small objects on a surface ``(cx, cy, hx, hy, top)``: ``count`` expected, none overlapping."""
    cx, cy, hx, hy, top = surface
    boxes, rects = [], []
    for _ in range(int(rng.poisson(count))):
        for _attempt in range(6):
            ox, oy = rng.uniform(0.03, 0.15, 2)
            if ox > hx - 0.03 or oy > hy - 0.03:
                continue
            x = rng.uniform(cx - hx + ox + 0.02, cx + hx - ox - 0.02)
            y = rng.uniform(cy - hy + oy + 0.02, cy + hy - oy - 0.02)
            if any(abs(x - a) < ox + c + 0.01 and abs(y - b) < oy + d + 0.01 for a, b, c, d in rects):
                continue
            oz = float(rng.uniform(0.02, max_height / 2.0))
            rects.append((x, y, ox, oy))
            boxes.append(Box((float(x), float(y), top + oz), (float(ox), float(oy), oz),
                             mats[int(rng.integers(len(mats)))].name, solid=False))
            break
    return boxes


def _dressing(rng, p: Placement, look: Style, mats: dict[str, list[Material]]) -> list[Box]:
    """What the style puts on a piece of furniture: books on shelves, clutter on tops, pillows."""
    hx, hy = p.sx / 2.0, p.sy / 2.0
    if p.kind == "shelf":
        return _books(rng, p, mats["books"]) + _clutter(rng, (p.x, p.y, hx, hy, SHELF_HEIGHT + 0.015),
                                                       0.5 * look.clutter, mats["clutter"])
    if p.kind == "table":
        return _clutter(rng, (p.x, p.y, hx, hy, TABLE_TOP), look.clutter, mats["clutter"])
    if p.kind == "cabinet":
        return _clutter(rng, (p.x, p.y, hx, hy, CABINET_TOP), look.clutter, mats["clutter"], max_height=0.25)
    if p.kind == "bed":
        m = mats["upholstery"][int(rng.integers(len(mats["upholstery"])))].name
        if p.along_x:
            return [Box((p.x - hx + 0.25, p.y + e * hy / 2, 0.66), (0.14, hy / 2 - 0.05, 0.06), m, solid=False)
                    for e in (-1, 1)]
        return [Box((p.x + e * hx / 2, p.y - hy + 0.25, 0.66), (hx / 2 - 0.05, 0.14, 0.06), m, solid=False)
                for e in (-1, 1)]
    return []


def _rug(rng, room: Room, mats: list[Material]) -> Box:
    w = float(rng.uniform(0.35, 0.65)) * room.width
    d = float(rng.uniform(0.35, 0.65)) * room.depth
    cx = (room.x0 + room.x1) / 2 + rng.uniform(-0.5, 0.5) * (room.width - w) / 2
    cy = (room.y0 + room.y1) / 2 + rng.uniform(-0.5, 0.5) * (room.depth - d) / 2
    return Box((float(cx), float(cy), 0.004), (w / 2, d / 2, 0.004), mats[int(rng.integers(len(mats)))].name,
               solid=False)


def generate_apartment(rng: np.random.Generator, *, apartment_id: str = "apt", style: str = "scandi",
                       look: np.random.Generator | None = None) -> Apartment:
    """A new apartment: 4-10 rooms in a 7-15 m by 6-11 m footprint.

    ``rng`` draws the layout (rooms, doors, furniture placement), ``look`` (default: a stream
    seeded from ``rng``) everything the eye sees in style ``style``: materials and textures,
    pictures, books, clutter, rugs, lights. With its own ``look`` stream, an apartment keeps its
    layout whatever its style.
    """
    st = STYLES[style] if style in STYLES else None
    if st is None:
        from ..errors import SimError

        raise SimError(f"unknown style {style!r} (known: {', '.join(STYLES)})")
    if look is None:
        look = np.random.default_rng(int(rng.integers(2**63)))
    width, depth = float(rng.uniform(7.0, 15.0)), float(rng.uniform(6.0, 11.0))
    target = int(np.clip(round(width * depth / rng.uniform(9.0, 14.0)), 4, 10))
    rooms, doors, walls = _split_rooms(rng, width, depth, target)
    _generator1_draws(rng, walls, doors, width, depth, rooms)
    taken: list[tuple] = []
    placements: list[Placement] = []
    for room in rooms:
        placements += _place_furniture(rng, room, doors, taken)

    mats = _materials(look, st)
    boxes: list[Box] = []
    wall_mats = mats["wall"]
    trim = mats["trim"][0].name
    for axis, line, lo, hi in walls:
        gaps = [d for d in doors if d.axis == axis and d.line == line and lo <= d.lo and d.hi <= hi]
        boxes += _wall_boxes(axis, line, lo, hi, gaps, wall_mats[int(look.integers(len(wall_mats)))].name)
        boxes += _decorations(look, axis, line, lo, hi, gaps, (-1, 1), mats["picture"], trim, st.pictures)
    outer = (("x", 0.0, 0.0, width, 1), ("x", depth, 0.0, width, -1), ("y", 0.0, 0.0, depth, 1), ("y", width, 0.0, depth, -1))
    for axis, line, lo, hi, inward in outer:
        boxes += _wall_boxes(axis, line, lo, hi, [], wall_mats[0].name)
        boxes += _decorations(look, axis, line, lo, hi, [], (inward,), mats["picture"], trim, st.pictures)
    # Floors per room (a few materials), rugs, one ceiling.
    for room in rooms:
        m = mats["floor"][int(look.integers(len(mats["floor"])))].name
        boxes.append(Box(((room.x0 + room.x1) / 2, (room.y0 + room.y1) / 2, -0.01),
                         (room.width / 2, room.depth / 2, 0.01), m, solid=False))
        if look.uniform() < st.rugs:
            boxes.append(_rug(look, room, mats["rug"]))
    boxes.append(Box((width / 2, depth / 2, WALL_HEIGHT + 0.01), (width / 2 + 0.1, depth / 2 + 0.1, 0.01),
                     mats["ceiling"][0].name, solid=False))
    for p in placements:
        soft = p.kind in ("bed", "sofa")
        group = mats["upholstery"] if soft else mats["furniture"]
        mat = group[int(look.integers(len(group)))].name
        mat2 = mats["furniture"][int(look.integers(len(mats["furniture"])))].name
        boxes += _furniture(p.kind, p.x, p.y, p.sx, p.sy, p.along_x, mat, mat2)
        boxes += _dressing(look, p, st, mats)
    # Lights: one per room near the ceiling, at the style's level and colour temperature.
    kelvin = float(look.uniform(*st.kelvin))
    intensity = float(look.uniform(*st.light_level))
    lights = []
    for room in rooms[:8]:
        r, g, b = kelvin_to_rgb(kelvin + look.normal(0.0, 150.0))
        k = intensity * look.uniform(0.85, 1.15)
        lights.append(Light(
            ((room.x0 + room.x1) / 2 + look.uniform(-0.5, 0.5), (room.y0 + room.y1) / 2 + look.uniform(-0.5, 0.5),
             WALL_HEIGHT - 0.2),
            (round(r * k, 3), round(g * k, 3), round(b * k, 3)),
        ))
    amb = float(look.uniform(*st.ambient))
    ambient = tuple(round(amb * (0.5 + 0.5 * c), 3) for c in kelvin_to_rgb(kelvin))
    used = {b.material for b in boxes}  # only these get textures made
    all_mats = tuple(m for group in mats.values() for m in group if m.name in used)
    return Apartment(apartment_id, (width, depth), tuple(rooms), tuple(doors), tuple(boxes), all_mats,
                     tuple(lights), ambient, tuple(p.kind for p in placements), style)


def _fmt(values) -> str:
    # Six significant digits: sub-millimetre agreement between the rendered boxes and the
    # footprints the collision test uses.
    return " ".join(f"{float(v):.6g}" for v in values)


def vertical_fov_deg(width: int, height: int, hfov_deg: float) -> float:
    """MuJoCo's vertical field of view for a horizontal one of ``hfov_deg`` at width x height."""
    return math.degrees(2.0 * math.atan(math.tan(math.radians(hfov_deg / 2.0)) * height / width))


def to_mjcf(apartment: Apartment, *, width: int, height: int, hfov_deg: float = 70.0) -> MjcfScene:
    """The apartment as an MJCF model, with a vertical fov matching ``hfov_deg`` at width x height.

    ``extent`` 1 makes MuJoCo's near and far planes the ``znear`` / ``zfar`` given here in
    metres (they scale with the extent).
    """
    fovy = vertical_fov_deg(width, height, hfov_deg)
    lines = [
        f'<mujoco model="{apartment.id}">',
        '  <statistic extent="1" center="0 0 1"/>',
        '  <visual>',
        f'    <global fovy="{fovy:.6f}" offwidth="{width}" offheight="{height}"/>',
        '    <map znear="0.05" zfar="30"/>',
        '    <quality shadowsize="0" offsamples="0"/>',
        f'    <headlight ambient="{_fmt(apartment.ambient)}" diffuse="0 0 0" specular="0 0 0"/>',
        '  </visual>',
        '  <asset>',
    ]
    for m in apartment.materials:
        lines.append(f'    <texture name="t_{m.name}" type="{m.kind}" file="{m.texture_file}"/>')
        # A tiled 2d texture repeats every `tile` metres (texuniform: MuJoCo maps one repeat over
        # two units at texrepeat 1); others map once over each face. A cube texture always maps
        # once per face: with texuniform MuJoCo samples it by direction, a starburst on long faces.
        uniform = m.tile > 0 and m.kind == "2d"
        repeat = 2.0 / m.tile if uniform else 1.0
        lines.append(f'    <material name="{m.name}" texture="t_{m.name}" texrepeat="{repeat:.6g} {repeat:.6g}" '
                     f'texuniform="{"true" if uniform else "false"}" specular="{m.specular}" shininess="0.3"/>')
    lines += ['  </asset>', '  <worldbody>']
    for light in apartment.lights:
        lines.append(f'    <light pos="{_fmt(light.pos)}" dir="0 0 -1" diffuse="{_fmt(light.diffuse)}" '
                     f'specular="0.1 0.1 0.1" castshadow="false" attenuation="1 0.05 0.02" cutoff="90"/>')
    vertical = {m.name for m in apartment.materials if m.kind == "2d" and m.vertical}
    for i, b in enumerate(apartment.boxes):
        hx, hy, hz = b.half
        frame = ""
        size = b.half
        if b.material in vertical:
            # A wall, picture or row of books: turn it so that its largest vertical faces are
            # the local x-y plane, which is where a 2d texture maps without stretching.
            if hy <= hx:
                size, frame = (hx, hz, hy), ' xyaxes="1 0 0 0 0 1"'
            else:
                size, frame = (hy, hz, hx), ' xyaxes="0 1 0 0 0 1"'
        lines.append(f'    <geom name="g{i}" type="box" pos="{_fmt(b.center)}" size="{_fmt(size)}"{frame} '
                     f'material="{b.material}" contype="0" conaffinity="0"/>')
    lines += ['  </worldbody>', '</mujoco>']
    # Each texture is made once per process and apartment (textures.texture_image caches them).
    return MjcfScene("\n".join(lines), images={m.texture_file: m.image() for m in apartment.materials})


class MjcfScene(str):
    """An MJCF document (the string) with the texture files it names: ``images`` maps each file
    name to its RGB image ``uint8 (H, W, 3)``, ``assets`` to PNG bytes, as
    ``mujoco.MjModel.from_xml_string(xml, assets)`` takes them. ``Renderer`` hands the images
    to MuJoCo directly (no PNG round trip); the text alone compares and prints as MJCF does."""

    images: dict[str, np.ndarray]

    def __new__(cls, text: str, *, images: dict[str, np.ndarray]):
        obj = super().__new__(cls, text)
        obj.images = images
        return obj

    @property
    def assets(self) -> dict[str, bytes]:
        from .textures import png_bytes

        return {name: png_bytes(image) for name, image in self.images.items()}
