"""What a node counts about itself, and its /diagnostics message.

``Health`` is plain Python (no rclpy) so that the ingest code and tests can use it; the nodes
turn it into a ``diagnostic_msgs/DiagnosticArray`` with ``to_diagnostics``.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass, field

import numpy as np

# Reasons a message is rejected (the keys of Health.bad).
UNKNOWN_ENCODING = "unknown_encoding"
SIZE_MISMATCH = "size_mismatch"
DEPTH_NAN = "depth_nan"
DEPTH_NEGATIVE = "depth_negative"
STAMP_ORDER = "stamp_out_of_order"     # behind the stream's clock (a jump back not, or not yet, confirmed)
STAMP_OUTLIER = "stamp_outlier"        # far ahead of it (a jump forward not, or not yet, confirmed)
UNKNOWN_ACTION = "unknown_action"
BAD_MESSAGE = "bad_message"            # anything else the decoders refuse
SCENE_DURING_TRAINING = "scene_change_during_training"


@dataclass
class Health:
    """Counters and a latency window, safe to update from several threads."""

    name: str
    counts: collections.Counter = field(default_factory=collections.Counter)
    bad: collections.Counter = field(default_factory=collections.Counter)
    values: dict = field(default_factory=dict)
    latency_window: int = 300
    _latencies: collections.deque = field(default=None, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def __post_init__(self):
        self._latencies = collections.deque(maxlen=self.latency_window)

    def count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.counts[key] += n

    def reject(self, reason: str) -> None:
        with self._lock:
            self.bad[reason] += 1

    def set(self, key: str, value) -> None:
        with self._lock:
            self.values[key] = value

    def latency(self, seconds: float) -> None:
        with self._lock:
            self._latencies.append(seconds)

    def latency_ms(self) -> tuple[float, float, float]:
        """Mean, p95 and max of the recent latencies in milliseconds (NaN when none)."""
        with self._lock:
            lat = np.array(self._latencies, dtype=np.float64) * 1e3
        if lat.size == 0:
            return (float("nan"),) * 3
        return float(lat.mean()), float(np.percentile(lat, 95)), float(lat.max())

    def snapshot(self) -> dict[str, str]:
        """Every counter and value as strings (a DiagnosticStatus's key/value pairs)."""
        mean, p95, worst = self.latency_ms()
        with self._lock:
            out = {k: str(v) for k, v in sorted(self.counts.items())}
            out.update({f"bad.{k}": str(v) for k, v in sorted(self.bad.items())})
            out["bad.total"] = str(sum(self.bad.values()))
            out.update({k: str(v) for k, v in sorted(self.values.items())})
        out.update({"latency_mean_ms": f"{mean:.2f}", "latency_p95_ms": f"{p95:.2f}", "latency_max_ms": f"{worst:.2f}"})
        return out


def to_diagnostics(health: Health, stamp, *, hardware_id: str = "cvo_ros"):
    """A ``DiagnosticArray`` with one status named after the node: WARN once anything was rejected."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    snap = health.snapshot()
    bad = int(snap["bad.total"])
    status = DiagnosticStatus(
        level=DiagnosticStatus.WARN if bad else DiagnosticStatus.OK,
        name=health.name,
        message=f"{bad} bad messages skipped" if bad else "ok",
        hardware_id=hardware_id,
        values=[KeyValue(key=k, value=v) for k, v in snap.items()],
    )
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array
