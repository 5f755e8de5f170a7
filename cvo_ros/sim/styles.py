"""Named visual styles: what an apartment's surfaces, colours, lights and clutter are drawn from.

A style fixes the texture families of each kind of surface, the palette (hue ranges,
saturation, value), the lighting level and colour temperature, and how much stands around
(pictures per metre of wall, clutter per piece of furniture, rugs). Apartments of one style
share a look and differ in every draw from it; apartments of different styles are a shift of
distribution for the network (the continual study's experiences).

``cvo sim --styles a,b`` lays the styles out in blocks over the apartments of the sequence
(``assign_styles``); without ``--styles`` each apartment draws its style from all of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SimError

Range = tuple[float, float]


@dataclass(frozen=True)
class Style:
    """One look. Hues are in turns (0..1, HSV); a colour is drawn in a hue range with the
    saturation and value ranges of its surface kind."""

    name: str
    description: str
    walls: tuple[str, ...]           # texture families of walls
    floors: tuple[str, ...]
    furniture: tuple[str, ...]       # of chunky furniture (cube-mapped)
    upholstery: tuple[str, ...]      # of beds and sofas
    art: tuple[str, ...]             # of pictures on the walls
    wall_hues: tuple[Range, ...]
    wall_sat: Range
    wall_val: Range
    floor_hues: tuple[Range, ...]
    floor_sat: Range
    floor_val: Range
    accent_hues: tuple[Range, ...]   # furniture, fabrics, art, books, clutter
    accent_sat: Range
    accent_val: Range
    light_level: Range               # diffuse intensity of each room's light
    ambient: Range                   # ambient light level
    kelvin: Range                    # colour temperature of the lights
    pictures: float                  # pictures per metre of wall (expected)
    clutter: float                   # small objects per furniture surface (expected)
    rugs: float                      # probability that a room has a rug


STYLES: dict[str, Style] = {s.name: s for s in (
    Style(
        name="scandi", description="light plaster and oak, pale fabrics, cool daylight, little clutter",
        walls=("plaster", "plaster", "laminate"), floors=("planks", "parquet"), furniture=("wood", "laminate"),
        upholstery=("fabric",), art=("poster", "picture"),
        wall_hues=((0.05, 0.15), (0.5, 0.6)), wall_sat=(0.0, 0.08), wall_val=(0.82, 0.95),
        floor_hues=((0.07, 0.11),), floor_sat=(0.25, 0.45), floor_val=(0.7, 0.85),
        accent_hues=((0.5, 0.65), (0.05, 0.12), (0.3, 0.4)), accent_sat=(0.1, 0.4), accent_val=(0.45, 0.9),
        light_level=(0.9, 1.1), ambient=(0.7, 0.8), kelvin=(5200, 6500),
        pictures=0.25, clutter=1.0, rugs=0.4,
    ),
    Style(
        name="classic", description="patterned wallpaper, dark parquet, rugs, framed paintings, warm dim light",
        walls=("damask", "stripes", "damask"), floors=("parquet", "planks"), furniture=("wood",),
        upholstery=("fabric",), art=("picture", "picture", "poster"),
        wall_hues=((0.0, 0.08), (0.25, 0.4), (0.55, 0.65)), wall_sat=(0.2, 0.5), wall_val=(0.6, 0.85),
        floor_hues=((0.04, 0.08),), floor_sat=(0.45, 0.7), floor_val=(0.3, 0.5),
        accent_hues=((0.95, 1.0), (0.0, 0.1), (0.3, 0.4)), accent_sat=(0.4, 0.8), accent_val=(0.25, 0.7),
        light_level=(0.9, 1.1), ambient=(0.75, 0.9), kelvin=(2700, 3300),
        pictures=0.45, clutter=2.5, rugs=0.8,
    ),
    Style(
        name="industrial", description="concrete and brick, tiles, dark metal and wood, neutral light",
        walls=("concrete", "brick", "concrete"), floors=("concrete", "tiles", "planks"), furniture=("laminate", "wood"),
        upholstery=("fabric",), art=("poster",),
        wall_hues=((0.02, 0.08), (0.0, 1.0)), wall_sat=(0.0, 0.35), wall_val=(0.45, 0.75),
        floor_hues=((0.0, 1.0),), floor_sat=(0.0, 0.12), floor_val=(0.35, 0.6),
        accent_hues=((0.0, 0.05), (0.55, 0.62), (0.1, 0.15)), accent_sat=(0.2, 0.7), accent_val=(0.15, 0.6),
        light_level=(0.9, 1.1), ambient=(0.8, 0.9), kelvin=(3800, 4600),
        pictures=0.2, clutter=1.5, rugs=0.2,
    ),
    Style(
        name="retro", description="saturated wallpaper and tiles, colourful furniture, busy shelves",
        walls=("stripes", "damask", "tiles"), floors=("tiles", "fabric", "parquet"), furniture=("laminate", "wood"),
        upholstery=("fabric",), art=("poster", "picture"),
        wall_hues=((0.1, 0.17), (0.45, 0.55), (0.85, 0.95)), wall_sat=(0.35, 0.7), wall_val=(0.55, 0.9),
        floor_hues=((0.0, 1.0),), floor_sat=(0.3, 0.7), floor_val=(0.35, 0.75),
        accent_hues=((0.0, 1.0),), accent_sat=(0.5, 0.95), accent_val=(0.4, 0.95),
        light_level=(0.9, 1.1), ambient=(0.75, 0.85), kelvin=(3300, 4200),
        pictures=0.35, clutter=3.0, rugs=0.5,
    ),
)}
STYLE_NAMES = tuple(STYLES)
STYLE_STREAM = 13  # the random stream (with seed and index) that picks an unassigned apartment's style


def style(name: str) -> Style:
    """The style called ``name``; SimError naming the known ones otherwise."""
    try:
        return STYLES[name]
    except KeyError:
        raise SimError(f"unknown style {name!r} (known: {', '.join(STYLE_NAMES)})") from None


def parse_styles(text: str | None) -> tuple[str, ...]:
    """``"scandi,classic"`` -> ("scandi", "classic"); empty or None -> () (every apartment draws)."""
    names = tuple(n.strip() for n in (text or "").split(",") if n.strip())
    for n in names:
        style(n)
    return names


def drawn_style(seed: int, index: int) -> str:
    """The style apartment ``index`` of data set ``seed`` draws when none is assigned."""
    return STYLE_NAMES[int(np.random.default_rng([int(seed), int(index), STYLE_STREAM]).integers(len(STYLE_NAMES)))]


def assign_styles(names, apartments: int, *, held_out: int = 0, seed: int = 0) -> tuple[str, ...]:
    """The style of each apartment of a data set.

    With ``names``, the apartments of the sequence (all but the last ``held_out``) take them in
    blocks, in the order given (6 apartments, a,b,c: a a b b c c), so that a continual run
    meets one style after another; the held-out apartments cycle through them, so that the
    unseen test holds every style. Without ``names``, apartment ``i`` draws its style from
    all of them with a stream of its own (the same whatever the number of apartments).
    """
    names = tuple(names)
    if not names:
        return tuple(drawn_style(seed, i) for i in range(apartments))
    sequence = apartments - held_out
    out = [names[min(i * len(names) // max(sequence, 1), len(names) - 1)] for i in range(sequence)]
    out += [names[j % len(names)] for j in range(held_out)]
    return tuple(out)


def kelvin_to_rgb(kelvin: float) -> tuple[float, float, float]:
    """The colour of a black body at ``kelvin`` (1000..40000 K), normalised to its largest
    channel (Tanner Helland's fit of the CIE data)."""
    t = float(np.clip(kelvin, 1000.0, 40000.0)) / 100.0
    r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    g = 99.4708025861 * np.log(t) - 161.1195681661 if t <= 66 else 288.1221695283 * (t - 60) ** -0.0755148492
    b = 255.0 if t >= 66 else (0.0 if t <= 19 else 138.5177312231 * np.log(t - 10) - 305.0447927307)
    rgb = np.clip(np.array([r, g, b]), 0.0, 255.0)
    rgb /= rgb.max()
    return tuple(round(float(v), 4) for v in rgb)
