"""Run a computation on two gloo ranks on this machine and return rank 0's result (the DDP tests
of the metrics: two ranks must equal one process)."""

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
    """``compute(rank)`` on ranks 0 and 1 (a module-level function: it is pickled into spawned
    processes); rank 0's return value."""
    out = tmp_path / "rank0.pt"
    mp.spawn(_worker, args=(2, _free_port(), str(out), compute), nprocs=2, join=True)
    return torch.load(out, weights_only=False)
