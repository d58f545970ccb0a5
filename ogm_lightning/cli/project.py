"""Project subcommands next to Lightning's: ``prepare``, ``data check|stats``, ``score``,
``report``, ``render``, ``toy`` (the study's toy experiments), ``ablate`` (run an ablation file, then its table)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ogm_lightning.channels import DEFAULT_EGO_FOOTPRINT_M
from ogm_lightning.errors import ConfigError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m ogm_lightning", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    prep = sub.add_parser(
        "prepare",
        help="write a data set: simulate a world, or import points | ogm | arrays | nuscenes | av2 | waymo | kitti",
    )
    src = prep.add_subparsers(dest="source", required=True)
    syn = src.add_parser("synthetic", help="simulate a traffic world")
    syn.add_argument("--out", required=True, help="data set directory to create")
    syn.add_argument(
        "--world",
        default="evidential",
        help="world simulation: evidential (LiDAR + Dempster-Shafer, default) or toy (the study's synthetic set)",
    )
    syn.add_argument(
        "--num-sequences",
        type=int,
        default=None,
        help="recordings to simulate (default: what the split sizes need)",
    )
    syn.add_argument("--seed", type=int, default=0)
    syn.add_argument("--train", type=int, default=300, help="train windows")
    syn.add_argument("--val", type=int, default=40, help="validation windows")
    syn.add_argument("--test", type=int, default=100, help="test windows")
    syn.add_argument("--test-long", type=int, default=100, help="long-test windows")
    syn.add_argument("--window", type=int, default=10, help="frames per train/val/test window")
    syn.add_argument("--long-window", type=int, default=20, help="frames per long-test window")
    syn.add_argument("--recording-frames", type=int, default=None, help="frames per recording")
    syn.add_argument("--frame-interval", type=float, default=None, help="seconds per frame")
    syn.add_argument("--workers", type=int, default=None, help="worker processes")
    syn.add_argument(
        "--flow",
        action="store_true",
        help="also write the true backward flow and instance grids (about 0.86x the grids' size)",
    )
    syn.add_argument("--overwrite", action="store_true", help="replace an existing directory")

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--out", required=True, help="data set directory to create")
    common.add_argument("--overwrite", action="store_true", help="replace an existing directory")
    common.add_argument("--frame-interval", type=float, default=0.1, help="seconds per frame")
    common.add_argument("--cell-size", type=float, default=1 / 3, help="metres per cell")
    common.add_argument(
        "--fractions",
        default=None,
        help="split fractions of the recordings, e.g. train=0.8,val=0.1,test=0.1",
    )
    common.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the shuffle of recordings into splits (points/ogm: default 0; arrays: each "
        "sequence is shuffled into a split by this seed, without --seed the splits are "
        "contiguous blocks in array order)",
    )
    ego = common.add_mutually_exclusive_group()
    ego.add_argument(
        "--ego-footprint",
        type=float,
        nargs=2,
        metavar=("LENGTH", "WIDTH"),
        default=None,
        help="ego vehicle length and width in metres, written to the manifest "
        "(default: ogm_lightning.channels.DEFAULT_EGO_FOOTPRINT_M)",
    )
    ego.add_argument(
        "--no-ego", action="store_true", help="the data hold no ego vehicle (manifest ego: null)"
    )
    windows = argparse.ArgumentParser(add_help=False)
    windows.add_argument("--window", type=int, default=10, help="frames per train/val/test window")
    windows.add_argument("--long-window", type=int, default=20, help="frames per long-test window")
    pts = src.add_parser(
        "points",
        parents=[common, windows],
        help="LiDAR point-cloud recordings (.npz) → evidential grids",
    )
    pts.add_argument(
        "sources", nargs="+", help=".npz files or directories of them (one per recording)"
    )
    pts.add_argument("--grid-size", type=int, default=128)
    pts.add_argument("--max-range", type=float, default=40.0, help="LiDAR range in metres")
    pts.add_argument(
        "--discount", type=float, default=0.9, help="ageing factor of the previous grid"
    )
    pts.add_argument(
        "--z-min",
        type=float,
        default=-1.5,
        help="(N, 3) points: ground limit, m relative to the LiDAR",
    )
    pts.add_argument(
        "--z-max",
        type=float,
        default=1.2,
        help="(N, 3) points: overhang limit, m relative to the LiDAR",
    )
    ogm = src.add_parser(
        "ogm",
        parents=[common, windows],
        help="evidential grid arrays of the field's public code (HDF5/hickle/.npz)",
    )
    ogm.add_argument(
        "paths", nargs="+", help="grid files (X_<split>.hkl with sources_<split>.hkl, .h5, .npz)"
    )
    ogm.add_argument("--key", default=None, help="dataset key of the grids inside the file")
    ogm.add_argument(
        "--layout",
        default="occ_free",
        choices=["occ_free", "free_occ"],
        help="order of the two mass channels",
    )
    from ogm_lightning.data.sources.drive_import import add_driving_parsers

    add_driving_parsers(src, [common, windows])
    arr = src.add_parser(
        "arrays", parents=[common], help="plain arrays (N, T, C, H, W) in .npy / .npz"
    )
    arr.add_argument("path", help=".npy or .npz file")
    arr.set_defaults(seed=None)  # --seed: shuffle sequences into splits (else contiguous blocks)
    arr.add_argument("--channels", required=True, help="comma-separated channel names of axis C")
    arr.add_argument(
        "--scale", type=float, default=None, help="divide integer arrays by this (e.g. 255)"
    )

    data = sub.add_parser(
        "data",
        help="check a data set or a predictions directory (strict validator), or print its class table",
    )
    dsub = data.add_subparsers(dest="action", required=True)
    chk = dsub.add_parser(
        "check", help="run the strict validator (a data set or a predictions directory)"
    )
    chk.add_argument("root")
    chk.add_argument("--header-only", action="store_true", help="skip the value scan")
    st = dsub.add_parser("stats", help="print the class table (samples, frames, cells per class)")
    st.add_argument("root")

    from ogm_lightning.cli.score import add_score_parser

    add_score_parser(sub)

    rep = sub.add_parser("report", help="join the test tables of several runs")
    rep.add_argument("runs", nargs="+", help="run directories (or their tables/metrics.csv)")
    rep.add_argument("--names", nargs="*", default=None, help="row labels, one per run")
    rep.add_argument(
        "--baseline", default=None, help="label of the baseline run for relative changes"
    )
    rep.add_argument("--out", default=None, help="directory for the joined CSV / Markdown")

    ren = sub.add_parser("render", help="PNG grids and GIFs of a data set or a predictions dir")
    ren.add_argument("root", help="data set directory or <run_dir>/predictions")
    ren.add_argument("--out", default=None, help="output directory (default: <DIR>_render)")
    ren.add_argument(
        "--sequences", type=int, nargs="+", default=None, help="indices (default: 0 1 2)"
    )
    ren.add_argument(
        "--channel", default="occupancy", help="a channel name, or 'semantic' (default occupancy)"
    )
    ren.add_argument("--split", default=None, help="data sets: split (default test_long)")
    ren.add_argument("--scale", type=int, default=None, help="tile enlargement (default ~256 px)")
    ren.add_argument("--fps", type=float, default=2.0, help="GIF frames per second")

    toy = sub.add_parser("toy", help="run a toy experiment of the study (CSV + PNG)")
    toy.add_argument("name", help="sliding-square, pdf-to-cdf or noise-to-gaussian")
    toy.add_argument("--out", required=True, help="directory for the CSV and PNG files")
    toy.add_argument("--quick", action="store_true", help="small sizes and steps (seconds)")
    toy.add_argument("--max-m", type=int, default=None, help="pdf-to-cdf: largest bin count")
    toy.add_argument("--repeats", type=int, default=None, help="pdf-to-cdf: repeats per m")
    toy.add_argument(
        "--normalise", nargs="+", default=None, help="noise-to-gaussian: mass and/or peak"
    )
    toy.add_argument(
        "--loss-scale", nargs="+", default=None, help="noise-to-gaussian: mean and/or cells"
    )

    abl = sub.add_parser("ablate", help="run the runs of an ablation file, then its table")
    abl.add_argument("config", help="ablation YAML (configs/ablation/*.yaml)")
    abl.add_argument("--print", action="store_true", help="only print the commands, one a line")
    abl.add_argument("--only", nargs="*", default=None, help="run only these runs (by name)")
    abl.add_argument("--out", default=None, help="output directory (default: the file's out)")
    return p


def run_project_command(argv: list[str]) -> int:
    """Parse ``argv`` and run a project subcommand; returns the exit status."""
    args = _parser().parse_args(argv)
    if args.command == "prepare":
        return _prepare(args)
    if args.command == "data":
        return _data(args)
    if args.command == "score":
        from ogm_lightning.cli.score import main as score_main

        return score_main(args)
    if args.command == "report":
        return _report(args)
    if args.command == "render":
        return _render(args)
    if args.command == "toy":
        from ogm_lightning.studies.toy import run_toy

        for path in run_toy(
            args.name,
            args.out,
            quick=args.quick,
            max_m=args.max_m,
            repeats=args.repeats,
            normalise=args.normalise,
            loss_scales=args.loss_scale,
        ):
            print(f"wrote {path}")
        return 0
    if args.command == "ablate":
        from ogm_lightning.cli.ablate import main as ablate_main

        return ablate_main(args.config, print_only=args.print, only=args.only, out=args.out)
    raise ConfigError(f"unknown command {args.command!r}")


def _fractions(text: str | None) -> dict[str, float] | None:
    if not text:
        return None
    out: dict[str, float] = {}
    for part in text.split(","):
        name, sep, value = part.partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise ConfigError(
                f"--fractions: expected name=value pairs like train=0.8,val=0.1, got {part!r}"
            )
    return out


def _import(args: argparse.Namespace) -> Path:
    from ogm_lightning.data import sources

    if args.source in sources.DRIVING_SOURCES:
        return sources.import_driving_args(args, _fractions(args.fractions))
    common = {
        "frame_interval": args.frame_interval,
        "cell_size": args.cell_size,
        "fractions": _fractions(args.fractions),
        "overwrite": args.overwrite,
        "ego_footprint": None
        if args.no_ego
        else tuple(args.ego_footprint or DEFAULT_EGO_FOOTPRINT_M),
    }
    if args.source == "arrays":
        return sources.import_arrays(
            args.path,
            args.out,
            channels=[c.strip() for c in args.channels.split(",")],
            scale=args.scale,
            seed=args.seed,
            **common,
        )
    lengths = {
        "train": args.window,
        "val": args.window,
        "test": args.window,
        "test_long": args.long_window,
    }
    if args.source == "points":
        return sources.import_point_clouds(
            args.sources,
            args.out,
            window_lengths=lengths,
            seed=args.seed,
            grid_size=args.grid_size,
            max_range=args.max_range,
            discount_factor=args.discount,
            z_limits=(args.z_min, args.z_max),
            **common,
        )
    return sources.import_ogm_arrays(
        args.paths,
        args.out,
        key=args.key,
        layout=args.layout,
        window_lengths=lengths,
        seed=args.seed,
        **common,
    )


def _prepare(args: argparse.Namespace) -> int:
    if args.source != "synthetic":
        out = _import(args)
    else:
        from ogm_lightning.data.generate import SyntheticConfig, generate_dataset

        cfg = SyntheticConfig(
            world=args.world,
            train=args.train,
            val=args.val,
            test=args.test,
            test_long=args.test_long,
            window=args.window,
            long_window=args.long_window,
            recording_frames=args.recording_frames,
            num_sequences=args.num_sequences,
            frame_interval=args.frame_interval,
            seed=args.seed,
            flow=args.flow,
        )
        out = generate_dataset(cfg, args.out, workers=args.workers, overwrite=args.overwrite)
    from ogm_lightning.data.validate import validate_dataset

    manifest = validate_dataset(out)
    sizes = ", ".join(
        f"{k} {v.num_sequences}×{v.sequence_length}" for k, v in manifest.splits.items()
    )
    print(f"wrote {out} ({sizes} frames)")
    return 0


def _data(args: argparse.Namespace) -> int:
    from ogm_lightning.data.stats import format_class_table
    from ogm_lightning.data.validate import validate_dataset

    if args.action == "check":
        from ogm_lightning.data.predictions import manifest_kind, validate_predictions

        if manifest_kind(args.root) == "predictions":
            pm = validate_predictions(args.root, deep=not args.header_only)
            print(
                f"OK {Path(args.root)}: predictions of {pm.num_sequences} sequences × "
                f"{pm.context} + {pm.horizon} frames; channels {', '.join(pm.channels)}"
            )
            return 0
        m = validate_dataset(args.root, deep=not args.header_only)
        sizes = ", ".join(
            f"{k}: {v.num_sequences} sequences × {v.sequence_length} frames"
            for k, v in m.splits.items()
        )
        arrays = ", ".join(m.arrays) or "none"
        print(f"OK {Path(args.root)}: {sizes}; channels {', '.join(m.channels)}; arrays {arrays}")
        return 0
    from ogm_lightning.data.format import load_manifest

    print(format_class_table(load_manifest(args.root)))
    return 0


def _report(args: argparse.Namespace) -> int:
    from ogm_lightning.report import join_reports

    text = join_reports(args.runs, names=args.names, baseline=args.baseline, out_dir=args.out)
    print(text)
    return 0


def _render(args: argparse.Namespace) -> int:
    from ogm_lightning.cli.render import render

    files = render(
        args.root,
        args.out,
        sequences=args.sequences,
        channel=args.channel,
        split=args.split,
        scale=args.scale,
        fps=args.fps,
    )
    print(f"wrote {len(files)} files to {files[0].parent}")
    return 0
