"""Plots of trajectories: over the apartment's occupancy map, and drift against distance travelled.

Headless (matplotlib's Agg), no evo plotting (it reads a settings file in the home folder).
The map is the nav2 map_server pair the simulator writes (``maps/<apartment>.yaml`` + PGM).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .trajectory import GROUND_TRUTH, path_length

STYLE = {GROUND_TRUTH: dict(color="k", lw=2.0, ls="-", label="ground truth"),
         "learned": dict(color="tab:blue", lw=1.2), "hybrid": dict(color="tab:green", lw=1.2),
         "geometric": dict(color="tab:orange", lw=1.2), "prior": dict(color="tab:red", lw=1.0, ls="--"),
         "zero": dict(color="tab:gray", lw=1.0, ls=":"), "live": dict(color="tab:blue", lw=1.2),
         "dead_reckoning": dict(color="tab:red", lw=1.0, ls="--")}
LABEL = {"prior": "dead reckoning (prior)", "zero": "zero motion", "live": "live odometry (vo_node)",
         "dead_reckoning": "dead reckoning (commanded steps)"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def read_map(yaml_path):
    """``(image uint8 (rows, cols), extent (x0, x1, y0, y1))`` of a map_server YAML + PGM (P5)."""
    import yaml

    yaml_path = Path(yaml_path)
    meta = yaml.safe_load(yaml_path.read_text())
    data = (yaml_path.parent / meta["image"]).read_bytes()
    fields, pos = [], 0
    while len(fields) < 4:  # magic, width, height, maxval: whitespace separated, '#' comments
        while data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            pos = data.index(b"\n", pos) + 1
            continue
        end = pos
        while not data[end:end + 1].isspace():
            end += 1
        fields.append(data[pos:end])
        pos = end
    if fields[0] != b"P5" or int(fields[3]) > 255:
        raise ValueError(f"{yaml_path}: only 8-bit binary PGM maps are read")
    w, h = int(fields[1]), int(fields[2])
    image = np.frombuffer(data, np.uint8, count=w * h, offset=pos + 1).reshape(h, w)
    res = float(meta["resolution"])
    x0, y0 = float(meta["origin"][0]), float(meta["origin"][1])
    return image, (x0, x0 + w * res, y0, y0 + h * res)


def _draw_map(ax, map_yaml) -> None:
    if map_yaml is None:
        return
    try:
        image, extent = read_map(map_yaml)
    except (OSError, ValueError, KeyError) as err:
        ax.set_title(f"(no map: {err})", fontsize=7)
        return
    ax.imshow(image, cmap="gray", vmin=0, vmax=255, extent=extent, origin="upper", alpha=0.6)


def draw_trajectories(ax, poses: dict, *, map_yaml=None, legend: bool = True) -> None:
    """``poses`` method -> (N, 3) on ``ax``, over the map, equal axes, zoomed to the trajectories."""
    _draw_map(ax, map_yaml)
    allxy = np.concatenate([p[:, :2] for p in poses.values()])
    for m, p in poses.items():
        style = dict(STYLE.get(m, {}))
        style.setdefault("label", LABEL.get(m, m))
        ax.plot(p[:, 0], p[:, 1], **style)
    gt = poses.get(GROUND_TRUTH)
    if gt is not None:
        ax.plot(*gt[0, :2], "ko", ms=5)
    lo, hi = allxy.min(0) - 0.5, allxy.max(0) + 0.5
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, map)")
    ax.set_ylabel("y (m, map)")
    if legend:
        ax.legend(fontsize=7, loc="best")


def draw_drift(ax, poses: dict, translation_errors: dict) -> None:
    """APE translation (m) of each method against the ground truth's distance travelled."""
    distance = path_length(poses[GROUND_TRUTH])
    for m, err in translation_errors.items():
        style = dict(STYLE.get(m, {}))
        style.setdefault("label", LABEL.get(m, m))
        ax.plot(distance[:len(err)], err, **style)
    ax.set_xlabel("distance travelled (m)")
    ax.set_ylabel("position error (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")


def plot_episode(item, path, *, map_yaml=None) -> Path:
    """One episode (``trajectory.EpisodeTrajectories``): trajectories over the map, drift beside."""
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with_drift = GROUND_TRUTH in item.poses and item.errors
    fig, axes = plt.subplots(1, 2 if with_drift else 1, figsize=(11 if with_drift else 6, 5), squeeze=False)
    draw_trajectories(axes[0, 0], item.poses, map_yaml=map_yaml)
    ep = item.episode
    axes[0, 0].set_title(f"{ep.apartment} episode {ep.episode} ({len(ep.rows)} steps)")
    if with_drift:
        draw_drift(axes[0, 1], item.poses, {m: e["ape_translation"] for m, e in item.errors.items()})
        axes[0, 1].set_title("drift: APE translation against distance travelled")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def draw_episodes(ax, items, methods, *, map_yaml=None, title: str = "") -> None:
    """Several episodes of one apartment on ``ax``: the ground truth and ``methods`` of each."""
    _draw_map(ax, map_yaml)
    xy, labelled = [], set()
    for t in items:
        for key in (GROUND_TRUTH, *methods):
            if key in t.poses:
                style = dict(STYLE.get(key, {}))
                style["label"] = None if key in labelled else ("ground truth" if key == GROUND_TRUTH else LABEL.get(key, key))
                labelled.add(key)
                ax.plot(t.poses[key][:, 0], t.poses[key][:, 1], **style)
                xy.append(t.poses[key][:, :2])
        if GROUND_TRUTH in t.poses:
            ax.plot(*t.poses[GROUND_TRUTH][0, :2], "ko", ms=4)
    if xy:
        xy = np.concatenate(xy)
        lo, hi = xy.min(0) - 0.5, xy.max(0) + 0.5
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_title(title or f"{len(items)} episodes", fontsize=9)
    ax.legend(fontsize=7, loc="best")


def plot_apartments(items, path, methods, *, maps=None, title: str = "") -> Path:
    """One panel per apartment: every episode's ground truth and ``methods`` over the map."""
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    maps = maps or {}
    apartments = list(dict.fromkeys(t.episode.apartment for t in items))
    fig, axes = plt.subplots(1, len(apartments), figsize=(max(6.5, 4.5 * len(apartments)), 4.8), squeeze=False)
    for ax, apt in zip(axes[0], apartments):
        mine = [t for t in items if t.episode.apartment == apt]
        draw_episodes(ax, mine, methods, map_yaml=maps.get(apt), title=f"{apt}: {len(mine)} episodes")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_methods(items, folder, *, maps=None) -> list[Path]:
    """One figure per method (``folder/<method>.png``): every episode of every apartment, the
    method against the ground truth over the map, one panel per apartment."""
    methods = list(dict.fromkeys(m for t in items for m in t.poses if m != GROUND_TRUTH))
    return [plot_apartments(items, Path(folder) / f"{m}.png", [m], maps=maps,
                            title=f"{LABEL.get(m, m)} against ground truth, each episode from its start")
            for m in methods]
