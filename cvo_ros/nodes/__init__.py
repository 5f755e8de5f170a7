"""The live system: ROS 2 nodes around the shared library (nothing here is imported by it).

- ``vo_node`` (``vo_node.py``): RGB-D frames + actions -> ``cvo/displacement`` and ``odom``, with
  hot model swaps on ``cvo/model_updated``; parameters in ``config/vo.yaml``.
- ``learner_node`` (``learner_node.py``, learning in ``lifelong.py``, storage in ``samples.py``):
  stores every frame durably, learns each finished apartment with the continual engine,
  announces checkpoints; parameters in ``config/learner.yaml``.
- ``player`` (``player.py``, also ``cvo play``): bags -> the graph as raw CDR, paced.
- ``cvo demo`` (``demo.py``): the three as processes on ``bags/``, then a report.

Shared by both nodes: ``ingest`` (checks and converts messages, feeds ``bagio.FrameSync``),
``health`` (counters, /diagnostics), ``params`` (typed parameters), ``qos`` (profiles).
Importing this package has no side effects; rclpy is imported by the node modules only.
"""
