"""The simulator: procedural apartments rendered with MuJoCo, recorded as RGB-D bags.

Public API::

    from cvo_ros.sim import generate_dataset, ensure_dataset, build_apartment, simulate_apartment

Modules: ``scenes`` (floor plans, furniture, materials, lights, MJCF), ``textures``
(procedural surface images), ``styles`` (named looks), ``render`` (MuJoCo offscreen colour +
depth), ``motion`` (actuation noise, velocity commands, collisions), ``planner`` (grid
shortest paths, oracle follower), ``episodes`` (walks and drives), ``noise`` (sensor noise),
``record`` (episodes -> bag), ``generate`` (the engine), ``command`` (``cvo sim``).
"""

from .generate import (ApartmentJob, apartment_id, build_apartment, ensure_dataset, generate_dataset,
                       simulate_apartment, statistics_table)

__all__ = ["ApartmentJob", "apartment_id", "build_apartment", "ensure_dataset", "generate_dataset",
           "simulate_apartment", "statistics_table"]
