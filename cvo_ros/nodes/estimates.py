"""The VO node's model slot and output messages (rclpy-free core where it can be).

``ModelSlot`` holds the active ``(estimator, meta, version)`` as one immutable record: a
pair reads it once and is computed wholly with that model, while a replacement loads in a
thread of its own and is swapped in with one reference assignment, between two pairs.
The estimate's covariance is the Estimator's own, per pair (calibrated; see cvo_ros.model).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..errors import CheckpointError, CvoError

# Of the action's expected motion standing in for a failed estimate: about the size of a step,
# so that whoever fuses the odometry trusts it little.
PRIOR_SIGMA = (0.25, 0.25, 0.5)


@dataclass(frozen=True)
class ActiveModel:
    estimator: object               # cvo_ros.model.Estimator, in the node's mode
    meta: dict
    version: int
    path: str


def load_active(path: str | Path, *, version: int, mode: str = "learned") -> ActiveModel:
    """Load a checkpoint into an Estimator in ``mode`` (all weights in place before anyone sees it).

    Torch's thread count is not touched here: it is the inference thread's to set, once.
    """
    from ..model import Estimator

    try:
        estimator = Estimator.from_checkpoint(path, mode=mode)
    except CvoError:
        raise
    except Exception as err:  # noqa: BLE001 - torch raises many kinds for a bad file
        raise CheckpointError(f"cannot load checkpoint {path}: {err}") from err
    return ActiveModel(estimator, dict(estimator.meta), int(version), str(path))


class ModelSlot:
    """The active model, and the newest announced one, loaded by one background thread.

    ``request`` only records what was announced; the loader thread checks the file's SHA-256
    when one was announced (``announce.verify``), loads the newest request, swaps it in, and
    goes on while a newer one came meanwhile (so a burst of announcements costs one load per
    version still newer than the active one, never a blocked caller). ``close`` refuses
    further requests and waits for the load in flight, so that nothing outlives its owner.
    """

    def __init__(self, active: ActiveModel, *, mode: str = "learned",
                 done: Callable[[ActiveModel | None, Exception | None, str], None] = lambda *a: None):
        self.active = active
        self.mode = mode
        self.done = done
        self._wanted: tuple[int, str, str | None] | None = None
        self._loading: threading.Thread | None = None
        self._closed = False
        self._lock = threading.Lock()

    def request(self, path: str, *, version: int, sha256: str | None = None) -> bool:
        """Ask for ``version`` at ``path`` (whose content must have ``sha256``, when given);
        False when it is not newer than the active or requested one, or the slot is closed."""
        with self._lock:
            newest = max(self.active.version, self._wanted[0] if self._wanted else -1)
            if self._closed or version <= newest:
                return False
            self._wanted = (version, str(path), sha256)
            if self._loading is None:  # else the loader takes this request before it ends (see _run)
                self._loading = threading.Thread(target=self._run, name="model-loader")
                self._loading.start()
            return True

    def _run(self) -> None:
        from .announce import verify

        while True:
            with self._lock:
                if self._closed or self._wanted is None or self._wanted[0] <= self.active.version:
                    self._wanted = None
                    # Given up under the lock: a thread still alive on its way out would
                    # otherwise look like a loader to the next request, which nobody then loads.
                    self._loading = None
                    return
                wanted = version, path, sha256 = self._wanted
            try:
                if sha256 is not None:
                    verify(path, sha256)
                new = load_active(path, version=version, mode=self.mode)
                new.estimator.warm_up()    # its first pair costs what every other does
            except Exception as err:  # noqa: BLE001 - reported through done(); the old model stays
                with self._lock:
                    if self._wanted == wanted:
                        self._wanted = None
                self.done(None, err, path)
                continue
            with self._lock:
                self.active = new          # the swap: one reference, read once per pair
            self.done(new, None, path)

    def join(self, timeout: float | None = None) -> None:
        with self._lock:
            thread = self._loading
        if thread is not None:
            thread.join(timeout)

    def close(self) -> None:
        """Refuse new requests, drop the waiting one, and wait for the load in flight to end."""
        with self._lock:
            self._closed = True
            self._wanted = None
        self.join()
