"""The demo's report of the live odometry as trajectories: per apartment, each episode of the VO
node's estimates and of dead reckoning from its ground-truth start, with APE / RPE and a plot."""

from __future__ import annotations

import numpy as np

from cvo_ros import geometry
from cvo_ros.nodes.demo import Live, live_trajectories, report_lines, trajectory_lines, write_outputs

PERIOD = 100_000_000


def _drive(live: Live, scene: str, rng, episodes=(6, 5), t0=10**9):
    """What the recorder hears of ``scene``: ground truth per frame, the commands, and the VO
    node's estimates (the truth plus noise) for every pair of an episode."""
    live.order.append(scene)
    poses, steps, actions = live.poses.setdefault(scene, {}), live.steps.setdefault(scene, []), live.actions.setdefault(scene, {})
    stamp = t0
    for n in episodes:
        pose = rng.uniform(1, 4, 3)
        poses[stamp] = pose
        for _ in range(n - 1):
            lin, ang = (0.25, 0.0) if rng.random() < 0.6 else (0.0, 0.5236)
            actions[stamp + PERIOD // 2] = (lin, ang)
            nxt = geometry.compose(pose, [lin + 0.02, 0.01, ang + 0.03])
            steps.append((stamp, stamp + PERIOD, geometry.relative(pose, nxt) + rng.normal(0, 0.005, 3)))
            pose, stamp = nxt, stamp + PERIOD
            poses[stamp] = pose
        stamp += 10 * PERIOD


def test_live_trajectories_are_integrated_per_episode_and_reported(tmp_path):
    rng = np.random.default_rng(1)
    live = Live()
    _drive(live, "apt_a", rng)
    _drive(live, "apt_b", rng, episodes=(7,), t0=5 * 10**9)
    summary = live_trajectories(live, tmp_path / "trajectories", maps=None)
    assert list(summary) == ["apt_a", "apt_b", "all"]
    assert summary["apt_a"]["episodes"] == 2 and summary["apt_a"]["poses"] == 11
    assert summary["all"]["episodes"] == 3
    live_ape = summary["all"]["methods"]["live"]["ape_translation"]["rmse"]
    dead_ape = summary["all"]["methods"]["dead_reckoning"]["ape_translation"]["rmse"]
    assert 0 < live_ape < dead_ape   # dead reckoning misses the actuation bias every step

    # The TUM files: the ground truth is the recorded poses, the live one integrates the estimates.
    ep = tmp_path / "trajectories" / "apt_a" / "ep001"
    gt, est = np.loadtxt(ep / "ground_truth.tum"), np.loadtxt(ep / "live.tum")
    truth = [live.poses["apt_a"][s] for s in sorted(live.poses["apt_a"])][6:]
    np.testing.assert_allclose(gt[:, 1:3], np.array(truth)[:, :2], atol=1e-12)
    deltas = np.stack([d for _, _, d in live.steps["apt_a"][5:]])
    np.testing.assert_allclose(est[:, 1:3], geometry.integrate(deltas, start=truth[0])[:, :2], atol=1e-12)
    dead = np.loadtxt(ep / "dead_reckoning.tum")
    assert dead.shape == gt.shape and np.allclose(dead[0], gt[0])
    assert (tmp_path / "trajectories.png").stat().st_size > 10_000

    lines = trajectory_lines(summary)
    assert any(line.startswith("apt_b") for line in lines) and "RPE/m" in "\n".join(lines)
    report = {"apartments": ["apt_a", "apt_b"], "learned": [], "per_apartment": [], "loss_matrix": [], "bwt": [],
              "fr": [], "vo_node": {}, "learner_node": {}, "seconds": 1.0, "trajectories": summary,
              "record": str(tmp_path / "record")}
    assert "Live odometry trajectories" in "\n".join(report_lines(report))
    write_outputs(report, live, tmp_path)
    md = (tmp_path / "report.md").read_text()
    assert "trajectories.png" in md and "evo_traj bag2" in md
