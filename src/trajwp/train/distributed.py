"""The navigator's training across processes (``torchrun``): each process's rank, the model wrapped for
DistributedDataParallel, and the barrier where rank 0 writes and the others wait."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from trajwp.train.run_files import environment_count


@dataclass
class DistributedContext:
    """This process's rank among ``world`` training processes (one process: rank 0 of 1)."""

    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0


def init_distributed(device: str) -> DistributedContext:
    """The context of this process: under ``torchrun`` (``WORLD_SIZE`` > 1) the process group is made
    (gloo on CPU, nccl on CUDA, one GPU per process), else a single process."""
    world = environment_count("WORLD_SIZE", 1, minimum=1)
    if world <= 1:
        return DistributedContext()
    import torch.distributed as dist

    if device == "cuda":  # one GPU per process on a node: "cuda" is then this process's own
        torch.cuda.set_device(environment_count("LOCAL_RANK", 0))
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device == "cuda" else "gloo")
    return DistributedContext(dist.get_rank(), dist.get_world_size())


def distributed_model(ten: torch.nn.Module) -> torch.nn.Module:
    """TEN wrapped for DistributedDataParallel. A decision with no ghost trajectory leaves the trajectory
    encoder out of the forward, so unused parameters must be expected: otherwise the process whose
    batch used them waits for the other's gradient forever."""
    return torch.nn.parallel.DistributedDataParallel(ten, find_unused_parameters=True)


def barrier(ctx: DistributedContext) -> None:
    """Wait for every process (nothing to wait for in one)."""
    if ctx.world > 1:
        import torch.distributed as dist

        dist.barrier()
