"""Procedural apartments: floor plans, furniture, materials and lights, and their MJCF.

An apartment is generated from one ``numpy.random.Generator``: the same seed gives the same
apartment. The floor plan is a binary space partition of a rectangle into rooms (thin ones
act as corridors); each partition wall gets one door, and later walls keep clear of earlier
doors, so every room is reachable. Furniture stands against walls or in the middle of rooms,
never in front of a door. Everything is an axis-aligned box, so the agent's collision test
is exact and cheap (``footprints``), and the MJCF is plain geoms with builtin textures.

Coordinates: ``map`` frame, metres, z up; the floor is z = 0.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, field

import numpy as np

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


@dataclass(frozen=True)
class Material:
    """A MuJoCo material with its own builtin texture."""

    name: str
    builtin: str  # checker | gradient | flat
    rgb1: tuple[float, float, float]
    rgb2: tuple[float, float, float]
    mark: str = "none"  # none | edge | random
    markrgb: tuple[float, float, float] = (0.0, 0.0, 0.0)
    random: float = 0.0
    repeat: tuple[float, float] = (1.0, 1.0)
    # No specular light and no headlight diffuse: shading is then view-independent, like
    # the baked lighting of Habitat's scanned apartments, so colours agree between frames.
    specular: float = 0.0
    # "2d" textures map onto a box's local x-y faces (to_mjcf turns walls so that their faces
    # are those); "cube" maps every face of chunky furniture.
    kind: str = "cube"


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

    @property
    def footprints(self) -> np.ndarray:
        """The obstacles the agent collides with, ``(N, 4)`` rows of (cx, cy, hx, hy)."""
        rows = [(b.center[0], b.center[1], b.half[0], b.half[1]) for b in self.boxes if b.solid]
        return np.asarray(rows, dtype=np.float64).reshape(-1, 4)


def _color(rng: np.random.Generator, hue: float, *, sat=(0.1, 0.6), val=(0.3, 0.95)) -> tuple[float, float, float]:
    h = (hue + rng.normal(0.0, 0.05)) % 1.0
    r, g, b = colorsys.hsv_to_rgb(h, rng.uniform(*sat), rng.uniform(*val))
    return (round(r, 3), round(g, 3), round(b, 3))


def _materials(rng: np.random.Generator) -> dict[str, list[Material]]:
    """A palette per apartment: a few hues from which every surface's texture is drawn."""
    hues = rng.uniform(0.0, 1.0, size=4)
    out: dict[str, list[Material]] = {"wall": [], "floor": [], "ceiling": [], "picture": [], "furniture": []}

    def pick(kind, i, builtins, *, sat, val, repeat, mark_p=0.5):
        hue = hues[rng.integers(len(hues))]
        builtin = str(rng.choice(builtins))
        c1 = _color(rng, hue, sat=sat, val=val)
        c2 = _color(rng, hue + rng.uniform(-0.1, 0.1), sat=sat, val=val)
        mark = str(rng.choice(["random", "random", "edge"])) if rng.uniform() < mark_p else "none"
        out[kind].append(Material(
            name=f"{kind}{i}", builtin=builtin, rgb1=c1, rgb2=c2, mark=mark,
            markrgb=_color(rng, hue + 0.5, sat=(0.0, 0.5), val=(0.1, 0.9)),
            random=round(float(rng.uniform(0.03, 0.15)), 3),
            repeat=(round(float(rng.uniform(*repeat)), 2),) * 2,
            specular=0.0,
            kind="cube" if kind == "furniture" else "2d",
        ))

    for i in range(3):
        pick("wall", i, ["gradient", "flat", "checker"], sat=(0.05, 0.45), val=(0.45, 0.95), repeat=(0.3, 1.5), mark_p=0.8)
    for i in range(3):
        pick("floor", i, ["checker", "checker", "gradient"], sat=(0.1, 0.6), val=(0.2, 0.8), repeat=(1.0, 4.0), mark_p=0.7)
    pick("ceiling", 0, ["flat", "gradient"], sat=(0.0, 0.15), val=(0.7, 1.0), repeat=(0.2, 1.0), mark_p=0.5)
    for i in range(4):
        pick("picture", i, ["checker", "gradient"], sat=(0.3, 1.0), val=(0.2, 1.0), repeat=(1.0, 2.0), mark_p=0.9)
    for i in range(5):
        pick("furniture", i, ["checker", "gradient", "flat"], sat=(0.2, 0.9), val=(0.15, 0.9), repeat=(2.0, 8.0), mark_p=0.6)
    return out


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


def _decorations(rng, axis: str, line: float, lo: float, hi: float, gaps: list[Door], sides: tuple[int, ...],
                 pictures: list[Material], trim: str) -> list[Box]:
    """Baseboards and pictures on the given sides (+1 / -1) of a wall: detail for the odometry to see."""
    boxes = []
    t = WALL_THICKNESS / 2.0
    pieces, cursor = [], lo
    for d in sorted(gaps, key=lambda d: d.lo):
        pieces.append((cursor, d.lo))
        cursor = d.hi
    pieces.append((cursor, hi))
    for a, b in pieces:
        if b - a < 0.3:
            continue
        for side in sides:
            off = line + side * (t + 0.01)
            mid, half = (a + b) / 2.0, (b - a) / 2.0
            c = (mid, off) if axis == "x" else (off, mid)
            h = (half, 0.01) if axis == "x" else (0.01, half)
            boxes.append(Box((c[0], c[1], 0.05), (h[0], h[1], 0.05), trim))
            for _ in range(int(rng.integers(0, 1 + int((b - a) / 1.5)))):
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


def _place_furniture(rng, room: Room, doors: list[Door], taken: list[tuple],
                     mats: list[Material]) -> tuple[list[Box], list[str]]:
    boxes, kinds = [], []
    n = int(rng.integers(1, 4 + int(room.width * room.depth > 10)))
    for _ in range(n * 6):
        if len(kinds) >= n:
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
        mat, mat2 = (mats[int(i)].name for i in rng.choice(len(mats), size=2, replace=False))
        boxes += _furniture(kind, float(x), float(y), float(sx), float(sy), along_x, mat, mat2)
        kinds.append(kind)
    return boxes, kinds


def generate_apartment(rng: np.random.Generator, *, apartment_id: str = "apt") -> Apartment:
    """A new apartment drawn from ``rng``: 4-10 rooms in a 7-15 m by 6-11 m footprint."""
    width, depth = float(rng.uniform(7.0, 15.0)), float(rng.uniform(6.0, 11.0))
    target = int(np.clip(round(width * depth / rng.uniform(9.0, 14.0)), 4, 10))
    rooms, doors, walls = _split_rooms(rng, width, depth, target)
    mats = _materials(rng)
    boxes: list[Box] = []
    wall_mats = mats["wall"]
    trim = mats["furniture"][0].name
    for axis, line, lo, hi in walls:
        gaps = [d for d in doors if d.axis == axis and d.line == line and lo <= d.lo and d.hi <= hi]
        boxes += _wall_boxes(axis, line, lo, hi, gaps, wall_mats[int(rng.integers(len(wall_mats)))].name)
        boxes += _decorations(rng, axis, line, lo, hi, gaps, (-1, 1), mats["picture"], trim)
    outer = (("x", 0.0, 0.0, width, 1), ("x", depth, 0.0, width, -1), ("y", 0.0, 0.0, depth, 1), ("y", width, 0.0, depth, -1))
    for axis, line, lo, hi, inward in outer:
        boxes += _wall_boxes(axis, line, lo, hi, [], wall_mats[0].name)
        boxes += _decorations(rng, axis, line, lo, hi, [], (inward,), mats["picture"], trim)
    # Floors per room (a few materials), one ceiling.
    for room in rooms:
        m = mats["floor"][int(rng.integers(len(mats["floor"])))].name
        boxes.append(Box(((room.x0 + room.x1) / 2, (room.y0 + room.y1) / 2, -0.01),
                         (room.width / 2, room.depth / 2, 0.01), m, solid=False))
    boxes.append(Box((width / 2, depth / 2, WALL_HEIGHT + 0.01), (width / 2 + 0.1, depth / 2 + 0.1, 0.01),
                     mats["ceiling"][0].name, solid=False))
    taken: list[tuple] = []
    kinds: list[str] = []
    for room in rooms:
        b, k = _place_furniture(rng, room, doors, taken, mats["furniture"])
        boxes += b
        kinds += k
    # Lights: one per room near the ceiling, warm or cool per apartment.
    tint = rng.uniform(0.0, 1.0)
    intensity = rng.uniform(0.6, 1.0)
    lights = []
    for room in rooms[:8]:
        r, g, b = colorsys.hsv_to_rgb((0.08 + 0.5 * tint) % 1.0, rng.uniform(0.0, 0.3), 1.0)
        k = intensity * rng.uniform(0.7, 1.2)
        lights.append(Light(
            ((room.x0 + room.x1) / 2 + rng.uniform(-0.5, 0.5), (room.y0 + room.y1) / 2 + rng.uniform(-0.5, 0.5),
             WALL_HEIGHT - 0.2),
            (round(r * k, 3), round(g * k, 3), round(b * k, 3)),
        ))
    amb = float(rng.uniform(0.4, 0.6))
    ambient = tuple(round(amb * c, 3) for c in colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.0, 0.2), 1.0))
    all_mats = tuple(m for group in mats.values() for m in group)
    return Apartment(apartment_id, (width, depth), tuple(rooms), tuple(doors), tuple(boxes), all_mats,
                     tuple(lights), ambient, tuple(kinds))


def _fmt(values) -> str:
    # Six significant digits: sub-millimetre agreement between the rendered boxes and the
    # footprints the collision test uses.
    return " ".join(f"{float(v):.6g}" for v in values)


def vertical_fov_deg(width: int, height: int, hfov_deg: float) -> float:
    """MuJoCo's vertical field of view for a horizontal one of ``hfov_deg`` at width x height."""
    return math.degrees(2.0 * math.atan(math.tan(math.radians(hfov_deg / 2.0)) * height / width))


def to_mjcf(apartment: Apartment, *, width: int, height: int, hfov_deg: float = 70.0) -> str:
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
        size = 128
        mark = f' mark="{m.mark}" markrgb="{_fmt(m.markrgb)}" random="{m.random}"' if m.mark != "none" else ""
        lines.append(f'    <texture name="t_{m.name}" type="{m.kind}" builtin="{m.builtin}" rgb1="{_fmt(m.rgb1)}" '
                     f'rgb2="{_fmt(m.rgb2)}" width="{size}" height="{size}"{mark}/>')
        lines.append(f'    <material name="{m.name}" texture="t_{m.name}" texrepeat="{_fmt(m.repeat)}" '
                     f'texuniform="true" specular="{m.specular}" shininess="0.3"/>')
    lines += ['  </asset>', '  <worldbody>']
    for light in apartment.lights:
        lines.append(f'    <light pos="{_fmt(light.pos)}" dir="0 0 -1" diffuse="{_fmt(light.diffuse)}" '
                     f'specular="0.1 0.1 0.1" castshadow="false" attenuation="1 0.05 0.02" cutoff="90"/>')
    kinds = {m.name: m.kind for m in apartment.materials}
    for i, b in enumerate(apartment.boxes):
        hx, hy, hz = b.half
        frame = ""
        size = b.half
        if kinds.get(b.material) == "2d" and min(hx, hy) < hz:
            # A vertical slab (wall, picture): turn it so that its faces are the local x-y
            # plane, which is where a 2d texture maps without stretching.
            if hy <= hx:
                size, frame = (hx, hz, hy), ' xyaxes="1 0 0 0 0 1"'
            else:
                size, frame = (hy, hz, hx), ' xyaxes="0 1 0 0 0 1"'
        lines.append(f'    <geom name="g{i}" type="box" pos="{_fmt(b.center)}" size="{_fmt(size)}"{frame} '
                     f'material="{b.material}" contype="0" conaffinity="0"/>')
    lines += ['  </worldbody>', '</mujoco>']
    return "\n".join(lines)
