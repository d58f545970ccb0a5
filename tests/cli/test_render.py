"""``render``: a data set or a predictions directory → PNG grids and GIFs, also through the CLI."""

from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest
import torch

from ogm_lightning import viz
from ogm_lightning.channels import SEMANTIC_CLASSES, STORAGE_SCALE
from ogm_lightning.cli import main
from ogm_lightning.cli.render import default_render_dir, render
from ogm_lightning.data.format import load_manifest, open_split
from ogm_lightning.data.predictions import PredictionsWriter, load_predictions
from ogm_lightning.errors import ConfigError, DataError


def _write_predictions(out, *, channels=("occupancy",), context=True, n=4, grid=(16, 16)):
    g = torch.Generator().manual_seed(0)
    w = PredictionsWriter(
        out,
        num_sequences=n,
        channels=list(channels),
        context=3,
        horizon=6,
        grid_shape=grid,
        context_channels=["occupancy"] if context else None,
    )
    w.create()
    c = len(channels)
    w.write(
        range(n),
        preds=torch.rand(n, 6, c, *grid, generator=g),
        target=torch.randint(0, 2, (n, 6, c, *grid), generator=g).float(),
        context=torch.rand(n, 3, 1, *grid, generator=g),
    )
    w.finalize()
    return out


def test_dataset_pngs_and_gifs(tiny_dataset, tmp_path):
    files = render(tiny_dataset, tmp_path / "r", sequences=[1, 3])
    names = sorted(f.name for f in files)
    assert names == [
        "test_long_seq00001.gif",
        "test_long_seq00001.png",
        "test_long_seq00003.gif",
        "test_long_seq00003.png",
    ]
    m = load_manifest(tiny_dataset)
    frames = iio.imread(tmp_path / "r" / "test_long_seq00003.gif", index=None)
    assert frames.shape[0] == m.splits["test_long"].sequence_length
    png = iio.imread(tmp_path / "r" / "test_long_seq00003.png")
    assert png.ndim == 3 and png.shape[2] in (3, 4)
    # the first tile of the grid is frame 0 of sequence 3 in the occupancy colours, enlarged 2x
    tile = viz.upscale(
        viz.occupancy_rgb(open_split(m, "test_long")[3, 0, 0] / STORAGE_SCALE), 256 // 128
    )
    assert _contains(png[..., :3], tile)
    assert not _contains(
        png[..., :3],
        viz.upscale(viz.occupancy_rgb(open_split(m, "test_long")[1, 0, 0] / STORAGE_SCALE), 2),
    )


def _contains(image: np.ndarray, tile: np.ndarray) -> bool:
    """Whether ``tile`` appears in ``image`` at some offset (candidates: offsets where a few
    probe pixels agree, then a full comparison)."""
    th, tw = tile.shape[:2]
    h, w = image.shape[0] - th + 1, image.shape[1] - tw + 1
    ok = np.ones((h, w), dtype=bool)
    for y, x in ((0, 0), (th - 1, tw - 1), (th // 2, tw // 2), (th // 3, 2 * tw // 3)):
        ok &= (image[y : y + h, x : x + w] == tile[y, x]).all(-1)
    ys, xs = np.nonzero(ok)
    return any(np.array_equal(image[y : y + th, x : x + tw], tile) for y, x in zip(ys, xs))


def test_dataset_default_out_split_and_errors(tiny_dataset, tmp_path):
    link = tmp_path / "data"
    link.symlink_to(tiny_dataset)
    files = render(link, split="val", channel="vehicle", scale=1)
    assert {f.parent for f in files} == {default_render_dir(link)} == {tmp_path / "data_render"}
    assert len(files) == 6 and all(f.name.startswith("val_") for f in files)
    with pytest.raises(ConfigError, match=r"--split 'nope': .* has splits"):
        render(tiny_dataset, tmp_path / "x", split="nope")
    with pytest.raises(ConfigError, match=r"--sequences \[4\]: .* holds sequences 0..3"):
        render(tiny_dataset, tmp_path / "x", sequences=[4])
    with pytest.raises(ConfigError, match=r"--channel 'cars': .* has channels"):
        render(tiny_dataset, tmp_path / "x", channel="cars")
    with pytest.raises(DataError, match="does not exist"):
        render(tmp_path / "missing")


def test_predictions_grid_matches_the_study_layout(tmp_path):
    out = _write_predictions(tmp_path / "predictions")
    files = render(out, sequences=[2])
    assert [f.name for f in files] == ["seq00002.png", "seq00002.gif"]
    p = load_predictions(out).sequence(2)
    expected = viz.prediction_grid(
        viz.occupancy_rgb(p["context"][:, 0]),
        viz.occupancy_rgb(p["target"][:, 0]),
        viz.occupancy_rgb(p["preds"][:, 0]),
        scale=16,
        title="seq 2 occupancy",
    )
    png = iio.imread(files[0])[..., :3]
    np.testing.assert_array_equal(png, expected)
    gif = iio.imread(files[1], index=None)
    assert gif.shape[0] == 3 + 6  # context frames, then every future step


def test_predictions_without_context_and_semantic(tmp_path):
    out = _write_predictions(
        tmp_path / "p", channels=("occupancy", *SEMANTIC_CLASSES), context=False, n=2
    )
    files = render(out, tmp_path / "r", channel="semantic")
    assert len(files) == 4
    gif = iio.imread(tmp_path / "r" / "seq00000.gif", index=None)
    assert gif.shape[0] == 6
    with pytest.raises(ConfigError, match="--split: .* holds predictions of one split"):
        render(out, tmp_path / "r", split="test")
    occ_only = _write_predictions(tmp_path / "q", n=1)
    with pytest.raises(ConfigError, match="--channel semantic: .* holds no semantic channels"):
        render(occ_only, tmp_path / "r2", channel="semantic")


def test_cli_render(tiny_dataset, tmp_path, capsys):
    out = _write_predictions(tmp_path / "predictions")
    assert main(["render", str(out), "--out", str(tmp_path / "r"), "--sequences", "[0, 3]"]) == 0
    assert "wrote 4 files" in capsys.readouterr().out
    assert (
        main(["render", str(tiny_dataset), "--out", str(tmp_path / "d"), "--sequences", "[0]"]) == 0
    )
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == [
        "test_long_seq00000.gif",
        "test_long_seq00000.png",
    ]
    assert main(["render", str(out), "--channel", "cars"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --channel 'cars'") and "Traceback" not in err
