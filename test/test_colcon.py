"""`colcon build` of the package in a fresh workspace, then the installed executables run:
the stand-in for `ros2 run cvo_ros <executable>`, which PyPI does not provide."""

from __future__ import annotations

import configparser
import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "cvo_ros"
# What a colcon workspace needs of the package: the ament_python files and the sources.
PACKAGE_FILES = ("package.xml", "setup.py", "setup.cfg")
PACKAGE_DIRS = ("resource", "cvo_ros", "config")
# Executables that must answer --help with a usage text and exit code 0.
ANSWER_HELP = ("cvo", "player", "vo_node", "learner_node")


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """A workspace with the package copied into src/, built once for this module's tests."""
    ws = tmp_path_factory.mktemp("colcon_ws")
    src = ws / "src" / PACKAGE
    src.mkdir(parents=True)
    for name in PACKAGE_FILES:
        shutil.copy2(REPO / name, src / name)
    for name in PACKAGE_DIRS:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    bindir = Path(sys.executable).parent
    env = dict(os.environ, PATH=f"{bindir}{os.pathsep}{os.environ.get('PATH', '')}")
    proc = subprocess.run([str(bindir / "colcon"), "build", "--event-handlers", "console_direct-"], cwd=ws, env=env,
                          capture_output=True, text=True, timeout=180)
    return ws, proc


def _installed_env(ws, ros_env):
    """What `source install/setup.sh` would add, on top of the test's ROS environment."""
    prefix = ws / "install" / PACKAGE
    (site,) = (prefix / "lib").glob("python3*/site-packages")
    bindir = Path(sys.executable).parent
    return dict(
        ros_env,
        PATH=f"{bindir}{os.pathsep}{ros_env.get('PATH', '')}",
        PYTHONPATH=str(site),
        AMENT_PREFIX_PATH=os.pathsep.join(p for p in (str(prefix), ros_env.get("AMENT_PREFIX_PATH")) if p),
    )


def _console_scripts(ws):
    (egg,) = (ws / "install" / PACKAGE / "lib").glob("python3*/site-packages/*.egg-info")
    entry = configparser.ConfigParser()
    entry.read(egg / "entry_points.txt")
    return dict(entry["console_scripts"])


def test_colcon_builds_the_package(workspace):
    ws, proc = workspace
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    # colcon skips a package it cannot parse without failing: check it was really built.
    assert "1 package finished" in out, out
    prefix = ws / "install" / PACKAGE
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (prefix / "share" / PACKAGE / "package.xml").read_text() == (REPO / "package.xml").read_text()
    configs = sorted(p.name for p in (REPO / "config").glob("*.yaml"))
    assert sorted(p.name for p in (prefix / "share" / PACKAGE / "config").glob("*.yaml")) == configs


def test_console_scripts_are_installed_where_ros2_run_looks(workspace, ros_env):
    ws, proc = workspace
    assert proc.returncode == 0, proc.stderr
    scripts = _console_scripts(ws)
    assert {"cvo", "vo_node", "learner_node", "player"} <= set(scripts)
    env = _installed_env(ws, ros_env)
    for name, target in scripts.items():
        exe = ws / "install" / PACKAGE / "lib" / PACKAGE / name
        assert exe.is_file() and os.access(exe, os.X_OK), exe
        module, func = (s.strip() for s in target.split(":"))
        if importlib.util.find_spec(module) is None:
            continue  # its area has not landed yet
        # The entry point resolves from the installed tree (not from this checkout).
        code = (f"import {module} as m, {PACKAGE}; assert callable(m.{func}); "
                f"print({PACKAGE}.__file__)")
        run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60,
                             cwd=ws)
        assert run.returncode == 0, run.stderr
        assert run.stdout.strip().startswith(str(ws / "install")), run.stdout


@pytest.mark.parametrize("name", ANSWER_HELP)
def test_installed_executable_answers_help(workspace, ros_env, name):
    ws, proc = workspace
    assert proc.returncode == 0, proc.stderr
    exe = ws / "install" / PACKAGE / "lib" / PACKAGE / name
    run = subprocess.run([str(exe), "--help"], env=_installed_env(ws, ros_env), capture_output=True, text=True,
                         timeout=60, cwd=ws)
    assert run.returncode == 0, run.stdout + run.stderr
    assert f"usage: {name}" in run.stdout, run.stdout
