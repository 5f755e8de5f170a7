"""Top-down occupancy maps of apartments in the nav2 map_server format (PGM + YAML).

Written next to a data set (``maps/<apartment>.pgm`` and ``.yaml``) so that a ROS user can
load the floor plan in RViz or nav2 and lay the ground-truth trajectories over it. The map
frame is ``map``, as ``ground_truth/pose``; cells are occupied where a footprint that blocks
the agent covers their centre (not inflated by the agent's radius).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .scenes import Apartment

MAP_RESOLUTION = 0.05


def occupancy(apartment: Apartment, *, resolution: float = MAP_RESOLUTION) -> np.ndarray:
    """``bool (rows, cols)``, row 0 at y = 0: cells whose centre lies in an obstacle footprint."""
    cols = int(math.ceil(apartment.size[0] / resolution))
    rows = int(math.ceil(apartment.size[1] / resolution))
    x = (np.arange(cols) + 0.5) * resolution
    y = (np.arange(rows) + 0.5) * resolution
    occ = np.zeros((rows, cols), dtype=bool)
    for cx, cy, hx, hy in apartment.footprints:
        occ[np.ix_((np.abs(y - cy) <= hy), (np.abs(x - cx) <= hx))] = True
    return occ


def write_map(apartment: Apartment, folder, *, resolution: float = MAP_RESOLUTION) -> Path:
    """Write ``<id>.pgm`` and ``<id>.yaml`` into ``folder``; returns the YAML's path."""
    import yaml

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    occ = occupancy(apartment, resolution=resolution)
    # PGM rows go top-down, map rows bottom-up (y up); occupied black, free white.
    pixels = np.where(occ[::-1], 0, 254).astype(np.uint8)
    pgm = folder / f"{apartment.id}.pgm"
    pgm.write_bytes(f"P5\n{pixels.shape[1]} {pixels.shape[0]}\n255\n".encode() + pixels.tobytes())
    meta = {"image": pgm.name, "mode": "trinary", "resolution": resolution, "origin": [0.0, 0.0, 0.0],
            "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.25}
    path = folder / f"{apartment.id}.yaml"
    path.write_text(yaml.safe_dump(meta, sort_keys=False))
    return path
