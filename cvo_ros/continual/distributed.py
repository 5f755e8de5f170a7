"""Training over several processes with ``torch.distributed``, as ``torchrun`` launches them.

``torchrun --nproc-per-node N -m cvo_ros.cli train CONFIG`` (or ``continual``) starts N copies
of the command with ``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``, ``MASTER_ADDR`` and
``MASTER_PORT`` set; the command calls ``init_from_env()`` first and ``shutdown()`` last.
Between the two, ``current()`` says which rank this is, and the trainer does the rest:

- every rank draws the same seeded epoch order; each global batch (``train.batch_size``
  pairs) is split evenly over the ranks, and DistributedDataParallel averages the
  gradients, weighted so that the step equals one process's step on the whole batch;
- losses are summed over ranks (``all_sum``), early stopping is decided on rank 0 and
  broadcast (``broadcast``);
- files (checkpoints, results) are written by rank 0 only (``is_main``), atomically.

Backend: ``nccl`` when CUDA is available (one GPU per rank, ``cuda:LOCAL_RANK``), ``gloo``
on CPUs; ``CVO_DIST_BACKEND`` overrides it. A single process (no ``WORLD_SIZE``, or 1) runs
exactly as without this module: every helper is then a no-op.
"""

from __future__ import annotations

import contextlib
import datetime
import os
from dataclasses import dataclass

# A collective waits this long for the slowest rank (building the shards of a large data set
# on rank 0 while the others wait at a barrier can take a while).
TIMEOUT = datetime.timedelta(hours=float(os.environ.get("CVO_DIST_TIMEOUT_HOURS", "4")))


@dataclass(frozen=True)
class World:
    """This process's place: ``rank`` of ``size`` (``local_rank`` on its node), ``backend``
    (None for a single process)."""

    rank: int = 0
    size: int = 1
    local_rank: int = 0
    backend: str | None = None

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.size > 1

    def describe(self) -> dict:
        """What results and checkpoints record."""
        return {"world_size": self.size, "backend": self.backend or "none"}


def current() -> World:
    """The world of this process (a single process unless ``init_from_env`` started one)."""
    import torch.distributed as dist

    if not (dist.is_available() and dist.is_initialized()):
        return World()
    return World(rank=dist.get_rank(), size=dist.get_world_size(),
                 local_rank=int(os.environ.get("LOCAL_RANK", dist.get_rank())), backend=dist.get_backend())


def init_from_env() -> World:
    """Join the process group ``torchrun`` describes in the environment (nothing when the
    environment names no world, or a world of one)."""
    import torch
    import torch.distributed as dist

    size = int(os.environ.get("WORLD_SIZE", "1"))
    if size <= 1 or (dist.is_available() and dist.is_initialized()):
        return current()
    backend = os.environ.get("CVO_DIST_BACKEND") or ("nccl" if torch.cuda.is_available() else "gloo")
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if backend == "nccl":
        torch.cuda.set_device(local_rank)
    dist.init_process_group(backend=backend, timeout=TIMEOUT)
    return current()


def shutdown() -> None:
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def device_for(device: str, world: World | None = None) -> str:
    """The device a rank trains on: ``cuda`` means this rank's GPU (``cuda:LOCAL_RANK``)."""
    world = world or current()
    if world.distributed and device == "cuda":
        return f"cuda:{world.local_rank}"
    return device


def _tensor_device(world: World):
    import torch

    return torch.device(f"cuda:{torch.cuda.current_device()}") if world.backend == "nccl" else torch.device("cpu")


def all_sum(values, world: World | None = None) -> list[float]:
    """``values`` (floats) summed over the ranks, in float64 (the values themselves alone)."""
    world = world or current()
    values = [float(v) for v in values]
    if not world.distributed:
        return values
    import torch
    import torch.distributed as dist

    t = torch.tensor(values, dtype=torch.float64, device=_tensor_device(world))
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return t.cpu().tolist()


def broadcast(obj, world: World | None = None, src: int = 0):
    """Rank ``src``'s ``obj`` on every rank (picklable objects)."""
    world = world or current()
    if not world.distributed:
        return obj
    import torch.distributed as dist

    box = [obj]
    dist.broadcast_object_list(box, src=src, device=_tensor_device(world) if world.backend == "nccl" else None)
    return box[0]


def gather(obj, world: World | None = None) -> list:
    """Every rank's ``obj``, in rank order, on every rank."""
    world = world or current()
    if not world.distributed:
        return [obj]
    import torch.distributed as dist

    out = [None] * world.size
    dist.all_gather_object(out, obj)
    return out


def barrier(world: World | None = None) -> None:
    world = world or current()
    if world.distributed:
        import torch.distributed as dist

        if world.backend == "nccl":
            dist.barrier(device_ids=[world.local_rank])
        else:
            dist.barrier()


@contextlib.contextmanager
def main_first(world: World | None = None):
    """Rank 0 runs the block first (building caches, say); the others run it after, when
    what it made is there to be read."""
    world = world or current()
    if not world.is_main:
        barrier(world)
    yield
    if world.is_main:
        barrier(world)


def shares(n: int, world: World | None = None) -> list[tuple[int, int]]:
    """``n`` items split as evenly as possible over the ranks: ``(start, stop)`` per rank, the
    larger shares first (``np.array_split``'s rule)."""
    world = world or current()
    base, extra = divmod(int(n), world.size)
    out, start = [], 0
    for r in range(world.size):
        stop = start + base + (1 if r < extra else 0)
        out.append((start, stop))
        start = stop
    return out
