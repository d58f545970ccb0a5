"""The ``sources`` section of :mod:`run`: conversion frames/s of ``prepare nuscenes|av2|waymo|kitti``
on the generated fixtures (tests/fixtures), in-process and with 2 worker processes, and in-process
on one scene per source at real LiDAR density (:mod:`real_density`)."""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path


def bench_sources(q: bool) -> list[dict[str, object]]:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "fixtures"))
    from make_av2 import make_av2
    from make_kitti import make_kitti
    from make_nuscenes import make_nuscenes
    from make_waymo import make_waymo

    from ogm_lightning.data.sources import import_driving

    scenes, frames = (2, 21) if q else (4, 41)
    from real_density import make_dense

    makers = {
        "nuscenes": lambda r: make_nuscenes(r, scenes=scenes, duration=(frames - 1) / 10),
        "av2": lambda r: make_av2(r, logs=scenes, sweeps=frames),
        "waymo": lambda r: make_waymo(r, segments=scenes, frames=frames),
        "kitti": lambda r: make_kitti(r, drives=scenes, sweeps=frames),
    }
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for source, make in makers.items():
            root = make(Path(tmp) / source)
            for workers in (0, 2):
                t0 = time.perf_counter()
                import_driving(
                    source,
                    root,
                    Path(tmp) / f"{source}-{workers}",
                    fractions={"train": 1.0},
                    window_lengths={"train": frames},
                    workers=workers,
                    progress=False,
                )
                dt = time.perf_counter() - t0
                rows.append(
                    {
                        "source": source,
                        "workers": workers,
                        "frames": scenes * frames,
                        "seconds": dt,
                        "frames/s": scenes * frames / dt,
                    }
                )
        dense_frames = 11 if q else 30
        for source in makers:
            root = make_dense(source, Path(tmp) / f"{source}-dense", dense_frames)
            t0 = time.perf_counter()
            import_driving(
                source,
                root,
                Path(tmp) / f"{source}-dense-out",
                fractions={"train": 1.0},
                window_lengths={"train": dense_frames},
                workers=0,
                progress=False,
            )
            dt = time.perf_counter() - t0
            rows.append(
                {
                    "source": f"{source} (real density)",
                    "workers": 0,
                    "frames": dense_frames,
                    "seconds": dt,
                    "frames/s": dense_frames / dt,
                }
            )
    return rows
