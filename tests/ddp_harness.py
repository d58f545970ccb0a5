"""Run a computation on two gloo ranks on this machine and return rank 0's result (the DDP tests
of the metrics and of the evaluation: two ranks must equal one process).

:func:`on_two_ranks` initialises the process group itself; :func:`on_two_launched_ranks` starts
the processes as ``torchrun`` would (the ranks in the environment), so that a
``Trainer(strategy="ddp", devices=2)`` inside them joins them instead of launching its own."""

from __future__ import annotations

import os
import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
import torch.multiprocessing as mp


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, out: str, compute: Callable[[int], Any]) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    torch.set_num_threads(1)
    dist.init_process_group(
        "gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world
    )
    try:
        result = compute(rank)
        if rank == 0:
            torch.save(result, out)
    finally:
        dist.destroy_process_group()


def on_two_ranks(compute: Callable[[int], Any], tmp_path: Path) -> Any:
    """``compute(rank)`` on ranks 0 and 1, rank 0's return value.

    The ranks are forked, as in :func:`on_two_launched_ranks`: they start with this process's
    imports instead of a fresh interpreter's import of torch (the session runs one intra-op
    thread, so no OpenMP pool is forked)."""
    out = tmp_path / "rank0.pt"
    mp.start_processes(
        _worker,
        args=(2, _free_port(), str(out), compute),
        nprocs=2,
        join=True,
        start_method="fork",
    )
    return torch.load(out, weights_only=False)


def _launched_worker(
    rank: int, world: int, port: int, out: str, compute: Callable[[int], Any]
) -> None:
    os.environ.update(
        MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), WORLD_SIZE=str(world), RANK=str(rank),
        LOCAL_RANK=str(rank), NODE_RANK="0", OMP_NUM_THREADS="1",
    )  # fmt: skip
    torch.set_num_threads(1)
    try:
        result = compute(rank)
        if rank == 0:
            torch.save(result, out)
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()


def on_two_launched_ranks(compute: Callable[[int], Any], tmp_path: Path) -> Any:
    """``compute(rank)`` on ranks 0 and 1 of an externally launched 2-process job whose process
    group ``compute`` creates (e.g. through Lightning's DDP strategy); rank 0's return value.

    The ranks are forked, so they start with this process's imports (seconds instead of a fresh
    interpreter's import of torch and Lightning each)."""
    out = tmp_path / "rank0.pt"
    mp.start_processes(
        _launched_worker,
        args=(2, _free_port(), str(out), compute),
        nprocs=2,
        join=True,
        start_method="fork",
    )
    return torch.load(out, weights_only=False)
