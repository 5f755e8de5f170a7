"""cvo_ros: online learned visual odometry from RGB-D frames, with lifelong updates.

Subpackages hold one concern each (``bagio``, ``sim``, ``model``, ``continual``, ``nodes``);
importing this package imports nothing heavy.
"""

__version__ = "0.1.0"
