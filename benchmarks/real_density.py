"""Conversion frames/s at real LiDAR density, per source, in-process on one core.

The fixtures are generated (tests/fixtures, ``dense=True``: a spinning LiDAR in the fixture world,
about 35,000 returns per sweep for nuScenes, 107,000 for av2, 150,000 valid pixels of a 64 x 2650
Waymo range image, 120,000 for KITTI), never downloaded. Each conversion runs in a fresh process
(``OMP_NUM_THREADS=1``, ``workers=0``); with ``--baseline DIR`` (a checkout of another revision, e.g.
``git archive <rev> | tar -x -C DIR``) the same fixtures are converted by that code too, the two
alternating, and the outputs compared.

    python benchmarks/real_density.py [--frames 30] [--repeats 2] [--baseline DIR] [--out FILE]

Prints one row per source and code: frames, wall seconds and CPU seconds of the process (medians
of the repeats), frames/s of each, and the load average of the machine before and after (wall
timings of a shared machine depend on its load; frames per CPU second is the rate per core).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("nuscenes", "av2", "waymo", "kitti")

_CONVERT = """
import sys, time, json, shutil
from pathlib import Path
from ogm_lightning.data.sources import import_driving
source, root, out, frames = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3]), int(sys.argv[4])
shutil.rmtree(out, ignore_errors=True)
t0, c0 = time.perf_counter(), time.process_time()
import_driving(source, root, out, fractions={"train": 1.0}, window_lengths={"train": frames},
               workers=0, progress=False)
print(json.dumps({"seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0}))
"""


def make_dense(source: str, root: Path, frames: int) -> Path:
    """One scene of ``frames`` frames at 0.1 s of ``source`` at real density under ``root``."""
    sys.path.insert(0, str(ROOT / "tests" / "fixtures"))
    from make_av2 import make_av2
    from make_kitti import make_kitti
    from make_nuscenes import make_nuscenes
    from make_waymo import make_waymo

    if source == "nuscenes":
        # the scene ends at its last keyframe (2 Hz): round the duration up to one
        return make_nuscenes(root, scenes=1, duration=0.5 * -(-(frames - 1) // 5), dense=True)
    if source == "av2":
        return make_av2(root, logs=1, sweeps=frames, dense=True)
    if source == "waymo":
        return make_waymo(root, segments=1, frames=frames, dense=True)
    return make_kitti(root, drives=1, sweeps=frames, dense=True)


def convert(code: Path, source: str, root: Path, out: Path, frames: int) -> tuple[float, float]:
    """Wall and CPU seconds to convert ``root`` with the package under ``code``, in a fresh
    process (the CPU time is the process's own: on a shared machine, frames per CPU second is the
    rate per core)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(code)}
    res = subprocess.run(
        [sys.executable, "-c", _CONVERT, source, str(root), str(out), str(frames)],
        env=env,
        capture_output=True,
        text=True,
        cwd=str(code),
    )
    if res.returncode:
        raise RuntimeError(f"{code}: converting {root} failed:\n{res.stderr[-3000:]}")
    rec = json.loads(res.stdout.strip().splitlines()[-1])
    return float(rec["seconds"]), float(rec["cpu_seconds"])


def compare(a: Path, b: Path) -> dict[str, float]:
    """Cells that differ between two converted data sets (all frames, all channels)."""
    import numpy as np

    from ogm_lightning.data.format import load_manifest, open_split

    x = np.asarray(open_split(load_manifest(a), "train"))
    y = np.asarray(open_split(load_manifest(b), "train"))
    diff = x != y
    return {
        "differing values": int(diff.sum()),
        "of": int(diff.size),
        "max abs diff": int(np.abs(x.astype(int) - y.astype(int)).max()),
        "per channel": diff.sum(axis=(0, 1, 3, 4)).tolist(),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--baseline", type=Path, default=None)
    ap.add_argument("--sources", default=",".join(SOURCES))
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    codes = {"this": ROOT}
    if args.baseline is not None:
        codes = {"baseline": args.baseline.resolve(), "this": ROOT}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for source in args.sources.split(","):
            root = make_dense(source, Path(tmp) / source, args.frames)
            load_before = os.getloadavg()
            times: dict[str, list[tuple[float, float]]] = {k: [] for k in codes}
            for _ in range(args.repeats):
                for name, code in codes.items():
                    out = Path(tmp) / f"{source}-{name}"
                    times[name].append(convert(code, source, root, out, args.frames))
            load_after = os.getloadavg()
            for name in codes:
                t = statistics.median(w for w, _ in times[name])
                cpu = statistics.median(c for _, c in times[name])
                rows.append(
                    {
                        "source": source,
                        "code": name,
                        "frames": args.frames,
                        "seconds": round(t, 3),
                        "frames/s": round(args.frames / t, 1),
                        "cpu seconds": round(cpu, 3),
                        "frames per cpu second": round(args.frames / cpu, 1),
                        "load avg before": [round(v, 2) for v in load_before],
                        "load avg after": [round(v, 2) for v in load_after],
                    }
                )
            if "baseline" in codes:
                rows[-1]["output vs baseline"] = compare(
                    Path(tmp) / f"{source}-baseline", Path(tmp) / f"{source}-this"
                )
            print(json.dumps(rows[-1] if "baseline" not in codes else rows[-2:]), flush=True)
    if args.out is not None:
        args.out.write_text(json.dumps({"time": time.ctime(), "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
