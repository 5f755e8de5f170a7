"""Trajectories: episodes as chains of pairs, TUM files, APE / RPE (evo) against hand-computed
cases and against evo's own command line tool, and ``cvo eval --trajectories`` on a shipped bag."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cvo_ros import geometry
from cvo_ros.model import trajectory as tr

REPO = Path(__file__).resolve().parents[2]
SECOND = 1_000_000_000


def _stamps(n, t0=5 * SECOND):
    return t0 + np.arange(n, dtype=np.int64) * (SECOND // 10)


def test_ape_and_rpe_equal_a_hand_computed_case():
    """Ground truth: 4 poses 1 m apart along a line at 30 degrees. The estimate drifts 0.1 m
    sideways per step and its last pose is turned by 0.2 rad more."""
    yaw = math.radians(30)
    along, side = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])
    gt = np.array([[*(k * along), yaw] for k in range(4)])
    est = np.array([[*(k * along + 0.1 * k * side), yaw] for k in range(4)])
    est[3, 2] += 0.2
    stamps = _stamps(4)
    e = tr.errors(tr.evo_trajectory(stamps, gt), tr.evo_trajectory(stamps, est))

    np.testing.assert_allclose(e["ape_translation"], [0.0, 0.1, 0.2, 0.3], atol=1e-12)
    np.testing.assert_allclose(e["ape_rotation"], [0, 0, 0, math.degrees(0.2)], atol=1e-9)
    assert tr.statistics(e["ape_translation"])["rmse"] == pytest.approx(math.sqrt((0.01 + 0.04 + 0.09) / 4), abs=1e-12)
    # Each step of the estimate moves (1, 0.1) in the previous pose's frame instead of (1, 0); the
    # last step also turns by 0.2 rad. Its relative error inv(gt_step) est_step: 0.1 m, then the same.
    np.testing.assert_allclose(e["rpe_step_translation"], [0.1, 0.1, 0.1], atol=1e-12)
    np.testing.assert_allclose(e["rpe_step_rotation"], [0, 0, math.degrees(0.2)], atol=1e-9)
    # Poses 1 m of ground-truth path apart are consecutive ones here: the same as per step.
    np.testing.assert_allclose(e["rpe_metre_translation"], e["rpe_step_translation"], atol=1e-12)


def test_a_method_that_stands_still_still_has_drift_per_metre():
    gt = geometry.integrate(np.tile([0.25, 0.0, 0.0], (12, 1)))
    zero = np.zeros_like(gt)
    stamps = _stamps(len(gt))
    e = tr.errors(tr.evo_trajectory(stamps, gt), tr.evo_trajectory(stamps, zero))
    # 1 m of ground-truth path is 4 steps: the estimate that stayed put is 1 m short each time.
    np.testing.assert_allclose(e["rpe_metre_translation"], np.ones(len(gt) - 4), atol=1e-9)
    np.testing.assert_allclose(e["ape_translation"], 0.25 * np.arange(len(gt)), atol=1e-12)


def test_episodes_break_where_frames_do_not_chain():
    prev = np.array([0, 1, 2, 10, 11, 12, 13])
    curr = np.array([1, 2, 3, 11, 12, 13, 14])
    episode = np.array([0, 0, 0, 1, 1, 2, 2])
    poses = np.arange(7 * 3, dtype=float).reshape(7, 3)
    eps = tr.episodes(prev, curr, episode, apartment="a", prev_poses=poses, curr_poses=poses + 1)
    assert [e.rows.tolist() for e in eps] == [[0, 1, 2], [3, 4], [5, 6]]
    assert [e.episode for e in eps] == [0, 1, 2]
    assert eps[1].stamps.tolist() == [10, 11, 12]
    np.testing.assert_array_equal(eps[1].ground_truth, np.vstack([poses[3], poses[3:5] + 1]))
    # A pair missing in the middle of an episode splits it; unknown poses leave no ground truth.
    poses[1] = np.nan
    eps = tr.episodes(np.array([0, 1, 3]), np.array([1, 2, 4]), np.zeros(3), apartment="a", prev_poses=poses[:3],
                      curr_poses=poses[:3])
    assert [e.rows.tolist() for e in eps] == [[0, 1], [2]]
    assert eps[0].ground_truth is None and eps[1].ground_truth is not None


def test_tum_files_hold_the_integrated_estimates(tmp_path):
    rng = np.random.default_rng(0)
    n = 9
    gt = geometry.integrate(rng.normal([0.2, 0.0, 0.1], 0.05, (n, 3)), start=(3.0, 2.0, 1.0))
    stamps = _stamps(n + 1)
    predictions = {"learned": rng.normal(0, 0.1, (n + 3, 3)), "zero": np.zeros((n + 3, 3))}
    rows = np.arange(2, 2 + n)   # the episode's pairs sit at rows 2.. of the store
    ep = tr.Episode("apt", 4, rows, stamps, gt)
    item = tr.episode_trajectories(ep, predictions, folder=tmp_path / "ep")
    assert sorted(p.name for p in (tmp_path / "ep").iterdir()) == ["ground_truth.tum", "learned.tum", "zero.tum"]
    for method, expected in (("ground_truth", gt), ("learned", geometry.integrate(predictions["learned"][rows], start=gt[0])),
                             ("zero", np.repeat(gt[:1], n + 1, 0))):
        rows_txt = np.loadtxt(item.files[method])
        assert rows_txt.shape == (n + 1, 8)
        np.testing.assert_allclose(rows_txt[:, 0], stamps * 1e-9, rtol=0, atol=1e-9)
        np.testing.assert_allclose(rows_txt[:, 1:3], expected[:, :2], atol=1e-12)
        np.testing.assert_allclose(rows_txt[:, 3], 0.0)
        yaw = geometry.quaternion_to_yaw(*rows_txt[:, 4:8].T)   # qx qy qz qw
        np.testing.assert_allclose(geometry.wrap_angle(yaw - expected[:, 2]), 0.0, atol=1e-12)
    np.testing.assert_allclose(item.errors["zero"]["ape_translation"], np.hypot(*(gt[:, :2] - gt[0, :2]).T), atol=1e-12)


def evo_ape(gt: Path, est: Path, home: Path, *extra) -> dict:
    """``evo_ape tum GT EST`` as a subprocess (its settings file in ``home``), its statistics."""
    res = home / f"{est.stem}.zip"
    env = dict(os.environ, HOME=str(home), MPLBACKEND="Agg")
    cmd = [str(Path(sys.executable).with_name("evo_ape")), "tum", str(gt), str(est), *extra, "--save_results",
           str(res), "--no_warnings"]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    with zipfile.ZipFile(res) as z:
        return json.loads(z.read("stats.json"))


def test_cvo_eval_writes_trajectories_whose_ape_evo_ape_confirms(tmp_path):
    """On a shipped apartment's test episode: TUM files of the ground truth (the bag's poses) and
    of each method's integrated estimates; the APE in the JSON equals evo_ape's on those files."""
    from cvo_ros.bagio import read_frames
    from cvo_ros.dataset import load_dataset
    from cvo_ros.model import pretrained_path
    from cvo_ros.model.evaluate import evaluate_checkpoint

    apt = "apt_003_s2026"
    doc = evaluate_checkpoint(pretrained_path(), [REPO / "bags"], apartments=[apt], modes=("learned",),
                              trajectories=tmp_path / "traj", plots=True)
    (episode,) = doc["trajectories"]["episodes"]
    test_ep = load_dataset(REPO / "bags").apartment(apt).split.test
    assert [episode["episode"]] == list(test_ep) and episode["pairs"] == doc["apartments"][apt]["count"]
    files = {m: Path(p) for m, p in episode["files"].items()}
    assert set(files) == {"ground_truth", "learned", "prior", "zero"}
    folder = tmp_path / "traj" / apt / f"ep{episode['episode']:03d}"
    assert (folder / "trajectory.png").stat().st_size > 10_000
    assert {p.name for p in (tmp_path / "traj" / "plots").iterdir()} == {"learned.png", "prior.png", "zero.png"}

    frames = [f for f in read_frames(REPO / "bags" / apt) if f.episode == episode["episode"]]
    gt = np.loadtxt(files["ground_truth"])
    np.testing.assert_allclose(gt[:, 0], np.array([f.stamp for f in frames]) * 1e-9, rtol=0, atol=1e-6)
    np.testing.assert_allclose(gt[:, 1:3], [f.pose[:2] for f in frames], atol=1e-9)
    np.testing.assert_allclose(np.loadtxt(files["learned"])[0, 1:3], frames[0].pose[:2], atol=1e-9)
    # Dead reckoning: each action's mean step (the training split's), integrated from the first pose.
    mean = doc["action_prior"]
    steps = np.array([mean[f.action.name.lower()] for f in frames[1:]])
    expected = geometry.integrate(steps, start=frames[0].pose)
    prior = np.loadtxt(files["prior"])
    np.testing.assert_allclose(prior[:, 1:3], expected[:, :2], atol=1e-6)
    np.testing.assert_allclose(geometry.wrap_angle(geometry.quaternion_to_yaw(*prior[:, 4:8].T) - expected[:, 2]), 0,
                               atol=1e-6)

    for method in ("learned", "prior"):
        ours = episode["methods"][method]["ape_translation"]
        theirs = evo_ape(files["ground_truth"], files[method], tmp_path)
        assert ours["rmse"] == pytest.approx(theirs["rmse"], abs=1e-6)
        assert ours["max"] == pytest.approx(theirs["max"], abs=1e-6)
    rot = evo_ape(files["ground_truth"], files["learned"], tmp_path, "--pose_relation", "angle_deg")
    assert episode["methods"]["learned"]["ape_rotation"]["rmse"] == pytest.approx(rot["rmse"], abs=1e-6)
    # One episode: the apartment's and the overall figures are that episode's.
    per = doc["apartments"][apt]["trajectories"]["methods"]["learned"]["ape_translation"]
    assert per["rmse"] == pytest.approx(episode["methods"]["learned"]["ape_translation"]["rmse"], abs=1e-12)
    assert doc["overall"]["trajectories"]["episodes"] == 1
    assert "APE (RMSE)" in doc["table"] and "RPE per metre" in doc["table"]
