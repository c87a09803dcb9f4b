"""Data parallelism over processes with ``torch.distributed``; every call is a no-op with one process.

Launch with ``torchrun --nproc-per-node=N train/...py``: each process reads ``RANK``, ``WORLD_SIZE`` and
``LOCAL_RANK``, simulates its own envs on GPU ``LOCAL_RANK`` (backend NCCL; gloo on the CPU), and seeds its
randomness with :meth:`DistributedContext.seed`. The parameters start identical (rank 0's, by
:meth:`DistributedContext.broadcast_module_`) and stay so: before each optimiser step the gradients are averaged
over the processes. The learner also sums its batch statistics (normaliser, advantage moments, mini-batch sample
counts, KL) over the processes, so an update over N processes equals an update over the union of their data
whose mini-batches are the unions of the ranks' mini-batches (exactly the same update with one mini-batch).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import torch
import torch.distributed as dist

__all__ = ["DistributedContext", "RankZeroLogger", "destroy_distributed", "init_distributed"]


@dataclass(frozen=True)
class DistributedContext:
    """Where this process sits among the data-parallel processes."""

    rank: int = 0
    """Global index of this process, in [0, world_size)."""
    world_size: int = 1
    """Processes taking part."""
    local_rank: int = 0
    """Index of this process on its host (its GPU index)."""
    device: torch.device = torch.device("cpu")
    """Device of this process's envs, networks and collectives."""

    @property
    def is_main(self) -> bool:
        """Whether this is rank 0 (the one that logs and writes checkpoints)."""
        return self.rank == 0

    @property
    def is_distributed(self) -> bool:
        """Whether more than one process takes part."""
        return self.world_size > 1

    def seed(self, base_seed: int) -> int:
        """The seed of this rank's randomness (exploration noise, env RNG keys): ``base_seed + rank``."""
        return base_seed + self.rank

    def env_offset(self, env_count: int) -> int:
        """Global index of this rank's first env, for ``env_count`` envs per rank (keys per-env RNG streams)."""
        return self.rank * env_count

    def all_reduce_sum_(self, tensor: torch.Tensor) -> None:
        """Sum ``tensor`` over the processes, in place."""
        if self.is_distributed:
            dist.all_reduce(tensor, op=dist.ReduceOp.SUM)

    def all_reduce_mean_(self, tensor: torch.Tensor) -> None:
        """Average ``tensor`` over the processes, in place."""
        if self.is_distributed:
            dist.all_reduce(tensor, op=dist.ReduceOp.SUM)
            tensor.div_(self.world_size)

    def all_reduce_gradients_(self, parameters: Iterable[torch.nn.Parameter]) -> None:
        """Average the gradients of ``parameters`` over the processes (one flat collective).

        A parameter without a gradient counts as a zero gradient on this rank, so every rank reduces the same
        layout; afterwards it holds the average.
        """
        if not self.is_distributed:
            return
        params = list(parameters)
        for param in params:
            if param.grad is None:
                param.grad = torch.zeros_like(param)
        flat = torch.cat([param.grad.reshape(-1) for param in params])
        self.all_reduce_mean_(flat)
        offset = 0
        for param in params:
            count = param.numel()
            param.grad.copy_(flat[offset:offset + count].view_as(param))
            offset += count

    def broadcast_module_(self, module: torch.nn.Module, *, src: int = 0) -> None:
        """Overwrite the parameters and buffers of ``module`` with those of rank ``src``."""
        if not self.is_distributed:
            return
        with torch.no_grad():
            for tensor in [*module.parameters(), *module.buffers()]:
                dist.broadcast(tensor.data, src=src)


def init_distributed(*, device: str | torch.device | None = None, timeout_s: float = 1800.0) -> DistributedContext:
    """Join the process group described by the torchrun environment, or run alone.

    Args:
        device: Device type to use (``"cuda"`` or ``"cpu"``); ``None``: CUDA when available. With CUDA each process
            takes GPU ``LOCAL_RANK`` (an explicit index in ``device`` is replaced by it when distributed).
        timeout_s: Collective timeout.

    Returns:
        The context; with ``WORLD_SIZE`` unset or 1 no process group is created.
    """
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if device is None:
        device = "cuda" if torch.cuda.is_available() else "cpu"
    device = torch.device(device)
    if device.type == "cuda":
        index = local_rank if world_size > 1 or device.index is None else device.index
        device = torch.device("cuda", index)
        torch.cuda.set_device(device)
    if world_size > 1 and not dist.is_initialized():
        from datetime import timedelta

        backend = "nccl" if device.type == "cuda" else "gloo"
        dist.init_process_group(backend, init_method="env://", rank=rank, world_size=world_size,
                                timeout=timedelta(seconds=timeout_s))
    return DistributedContext(rank=rank, world_size=world_size, local_rank=local_rank, device=device)


def destroy_distributed() -> None:
    """Leave the process group, if one was joined."""
    if dist.is_initialized():
        dist.destroy_process_group()


class RankZeroLogger:
    """Prints and TensorBoard scalars from rank 0 only; on other ranks every method does nothing.

    Attributes:
        context: The distributed context.
        log_dir: TensorBoard directory (``None``: print only).
    """

    def __init__(self, context: DistributedContext, log_dir: str | os.PathLike | None = None) -> None:
        """A logger whose TensorBoard writer (rank 0, with ``log_dir``) opens at the first scalars: a run that stops
        before its first iteration leaves no log directory behind."""
        self.context = context
        self.log_dir = log_dir
        self._writer = None
        self._closed = False

    def print(self, message: str) -> None:
        """Print ``message`` on rank 0 (flushed)."""
        if self.context.is_main:
            print(message, flush=True)

    def scalars(self, values: Mapping[str, float], step: int, *, prefix: str = "") -> None:
        """Write ``values`` as TensorBoard scalars ``prefix + name`` at ``step`` (rank 0, with a ``log_dir``)."""
        if not self.context.is_main or self.log_dir is None or self._closed:
            return
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            # Flushed every 10 s: a killed run keeps its curves.
            self._writer = SummaryWriter(log_dir=os.fspath(self.log_dir), flush_secs=10)
        for name, value in values.items():
            self._writer.add_scalar(prefix + name, value, step)

    def close(self) -> None:
        """Flush and close the writer; later scalars are dropped."""
        self._closed = True
        if self._writer is not None:
            self._writer.close()
            self._writer = None
