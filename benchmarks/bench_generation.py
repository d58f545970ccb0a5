"""Generation speed of the synthetic worlds: sequences/s and frames/s with 1 and N worker processes.

Usage::

    python benchmarks/bench_generation.py [--sequences 24] [--frames 40] [--workers 1 2]

Each sequence is one world recording (``--frames`` frames, plus the evidential world's warm-up
scans). Worker processes are started with ``spawn`` (as in data generation) and timed after a
warm-up task, so import time is not counted.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time

import numpy as np


def _one(args: tuple[str, int, int]) -> int:
    world, seed, frames = args
    from ogm_lightning.data.worlds.evidential import generate_evidential_sequence
    from ogm_lightning.data.worlds.toy import generate_toy_sequence

    rng = np.random.default_rng(seed)
    if world == "evidential":
        x = generate_evidential_sequence(rng, frames, frame_interval=0.1)
    else:
        x = generate_toy_sequence(rng, frames, frame_interval=1.0)
    return int(x.shape[0])


def bench(
    world: str, sequences: int, frames: int, workers: int
) -> tuple[float, float, float | None]:
    """``(sequences/s, frames/s, sequences per CPU-second)`` of ``world`` with ``workers``
    processes (1: in-process; the CPU-time figure, only measured in-process, does not depend on
    other load on the machine)."""
    jobs = [(world, s, frames) for s in range(sequences)]
    cpu = None
    if workers <= 1:
        _one(jobs[0])  # imports and caches
        t0, c0 = time.perf_counter(), time.process_time()
        done = sum(_one(j) for j in jobs)
        cpu = sequences / (time.process_time() - c0)
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(workers) as pool:
            pool.map(_one, jobs[:workers])  # start the workers and import the package
            t0 = time.perf_counter()
            done = sum(pool.imap_unordered(_one, jobs))
    dt = time.perf_counter() - t0
    return sequences / dt, done / dt, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=24)
    ap.add_argument(
        "--frames", type=int, default=40, help="frames per evidential recording (10 Hz)"
    )
    ap.add_argument("--toy-frames", type=int, default=30, help="frames per toy recording (1 Hz)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    a = ap.parse_args()
    print(
        f"{'world':<11} {'frames':>6} {'workers':>7} {'seq/s':>8} {'frames/s':>9} {'seq/cpu-s':>10}"
    )
    for world, frames in (("evidential", a.frames), ("toy", a.toy_frames)):
        for w in a.workers:
            sps, fps, cpu = bench(world, a.sequences, frames, w)
            cpu_s = f"{cpu:>10.2f}" if cpu is not None else f"{'-':>10}"
            print(f"{world:<11} {frames:>6} {w:>7} {sps:>8.2f} {fps:>9.1f} {cpu_s}")


if __name__ == "__main__":
    main()
