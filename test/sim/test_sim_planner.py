"""The grid planner and the oracle follower."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cvo_ros.errors import SimError
from cvo_ros.sim.episodes import walk
from cvo_ros.sim.planner import GOAL_RADIUS, Follower, OccupancyGrid, distance_field
from cvo_ros.types import Action

# A 4 x 3 m room (walls 0.1 thick) split by a wall at x = 2 with a 0.8 m gap at y in [2.0, 2.8].
ROOM = np.array([
    [2.0, -0.05, 2.1, 0.05], [2.0, 3.05, 2.1, 0.05], [-0.05, 1.5, 0.05, 1.6], [4.05, 1.5, 0.05, 1.6],
    [2.0, 1.0, 0.05, 1.0],    # the dividing wall from y = 0 to 2.0
    [2.0, 2.9, 0.05, 0.1],    # and from 2.8 to 3.0
])


def test_distance_field_is_the_8_connected_path_length():
    free = np.ones((5, 7), dtype=bool)
    field = distance_field(free, (2, 0), resolution=0.1)
    assert field[2, 6] == pytest.approx(0.6)
    assert field[0, 2] == pytest.approx(0.2 * math.sqrt(2))
    free[:, 3] = False
    free[4, 3] = True  # the only way through is the bottom row
    field = distance_field(free, (0, 0), resolution=1.0)
    assert np.isinf(field[0, 3])
    # Down to the gap at (4, 3) and back up: twice 3 diagonal cells and 1 straight one.
    assert field[0, 6] == pytest.approx(2 * (3 * math.sqrt(2) + 1))
    with pytest.raises(SimError, match="not free"):
        distance_field(free, (1, 3))


def test_grid_keeps_the_radius_and_finds_one_component():
    grid = OccupancyGrid.build(ROOM, (4.0, 3.0))
    comp = grid.largest_component()
    assert comp.sum() == grid.free.sum()  # the door joins both halves
    assert not grid.free[grid.cell((2.0, 1.0))]     # in the wall
    assert not grid.free[grid.cell((2.2, 1.0))]     # within the radius of it
    assert grid.free[grid.cell((2.0, 2.4))]         # in the doorway


def test_follower_goes_through_the_door_and_stops_at_the_goal():
    grid = OccupancyGrid.build(ROOM, (4.0, 3.0))
    follower = Follower(grid, (3.2, 0.6))
    ep = walk(grid, follower, (0.8, 0.6, 0.0), None)  # noiseless
    assert np.linalg.norm(ep.poses[-1, :2] - follower.goal) < GOAL_RADIUS
    assert follower.next_action(ep.poses[-1]) == Action.STOP
    # The path crosses x = 2 through the gap, not the wall.
    cross = np.flatnonzero(np.diff(np.sign(ep.poses[:, 0] - 2.0)) != 0)
    assert len(cross) >= 1 and np.all(ep.poses[cross, 1] > 2.0)
    # Geodesic, not straight: longer than the 2.4 m between start and goal.
    assert (ep.actions == Action.FORWARD).sum() * 0.25 > 3.0
    assert ep.collisions.sum() <= 3  # a narrow door may be touched, but it is passed


def test_follower_turns_towards_a_goal_behind():
    grid = OccupancyGrid.build(ROOM, (4.0, 3.0))
    follower = Follower(grid, (0.5, 1.5))
    assert follower.next_action((1.5, 1.5, 0.0)) in (Action.LEFT, Action.RIGHT)
    assert follower.next_action((1.5, 1.5, math.pi)) == Action.FORWARD
    assert follower.next_action((1.5, 1.5, math.pi / 2)) == Action.LEFT
