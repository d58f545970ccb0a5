"""ogm_lightning.viz on known arrays: colours, ego marker, layout, sizes, files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from ogm_lightning import viz
from ogm_lightning.channels import SEMANTIC_CLASSES
from ogm_lightning.errors import ConfigError, ShapeError

DARK_BLUE, GREEN, YELLOW = (68, 1, 84), (33, 145, 140), (253, 231, 37)


def close(rgb: np.ndarray, ref: tuple[int, int, int], tol: int = 2) -> bool:
    return bool(np.all(np.abs(rgb.astype(int) - np.array(ref)) <= tol))


# --------------------------------------------------------------------------- occupancy colours
def test_occupancy_colours_free_unknown_occupied() -> None:
    rgb = viz.occupancy_rgb(np.array([[0.0, 0.5, 1.0]]))
    assert rgb.shape == (1, 3, 3) and rgb.dtype == np.uint8
    free, unknown, occupied = rgb[0]
    assert close(free, DARK_BLUE) and close(unknown, GREEN) and close(occupied, YELLOW)
    # perceptual reading: free dark and blue-ish, unknown green-dominant, occupied bright yellow
    assert free.max() < 100 and free[2] > free[1]
    assert unknown[1] > unknown[0]
    assert occupied[0] > 200 and occupied[1] > 200 and occupied[2] < 80
    luminance = rgb[0].astype(float) @ np.array([0.299, 0.587, 0.114])
    assert luminance[0] < luminance[1] < luminance[2]  # monotone lightness


def test_occupancy_clips_and_flags_nan() -> None:
    rgb = viz.occupancy_rgb(np.array([-1.0, 2.0, np.nan, np.inf]))
    assert close(rgb[0], DARK_BLUE) and close(rgb[1], YELLOW)
    assert tuple(rgb[2]) == viz.NAN_COLOR and tuple(rgb[3]) == viz.NAN_COLOR


def test_occupancy_accepts_tensors_and_batches() -> None:
    t = torch.full((2, 3, 4, 5), 1.0, dtype=torch.bfloat16)
    rgb = viz.occupancy_rgb(t)
    assert rgb.shape == (2, 3, 4, 5, 3) and close(rgb[1, 2, 3, 4], YELLOW)


# --------------------------------------------------------------------------- semantic colours
def test_semantic_one_hot_colours() -> None:
    n = len(SEMANTIC_CLASSES)
    onehot = np.eye(n, dtype=np.float32).reshape(n, 1, n)  # cell j is class j
    rgb = viz.semantic_rgb(onehot)
    expected = {
        "free": (0, 0, 0),
        "unknown": (0, 128, 128),
        "static": (0, 255, 255),
        "vehicle": (255, 255, 0),
        "pedestrian": (255, 0, 0),
        "cyclist": (0, 255, 0),
    }
    for j, name in enumerate(SEMANTIC_CLASSES):
        assert tuple(rgb[0, j]) == expected[name], name
    # intensity of a one-hot map is the same picture
    assert np.array_equal(viz.semantic_rgb(onehot, mode="intensity"), rgb)


def test_semantic_argmax_and_intensity_of_probabilities() -> None:
    names = list(SEMANTIC_CLASSES)
    p = np.zeros((len(names), 1, 1), dtype=np.float32)
    p[names.index("vehicle")] = 0.6
    p[names.index("pedestrian")] = 0.4
    assert tuple(viz.semantic_rgb(p)[0, 0]) == (255, 255, 0)
    mix = viz.semantic_rgb(p, mode="intensity")[0, 0]
    assert tuple(mix) == (255, 153, 0)  # 0.6 yellow + 0.4 red, clipped at 255


def test_semantic_subset_leaves_background_black() -> None:
    p = np.array(
        [[[0.9, 0.2]], [[0.05, 0.3]]], dtype=np.float32
    )  # (C=2, 1, 2): vehicle, pedestrian
    rgb = viz.semantic_rgb(p, ["vehicle", "pedestrian"])
    assert tuple(rgb[0, 0]) == (255, 255, 0) and tuple(rgb[0, 1]) == (0, 0, 0)


def test_semantic_errors() -> None:
    with pytest.raises(ShapeError, match="C = 6"):
        viz.semantic_rgb(np.zeros((3, 4, 4)))
    with pytest.raises(ConfigError, match="no colour"):
        viz.semantic_rgb(np.zeros((1, 4, 4)), ["occupancy"])
    with pytest.raises(ConfigError, match="mode"):
        viz.semantic_rgb(np.zeros((6, 4, 4)), mode="max")


# --------------------------------------------------------------------------- ego vehicle
def test_ego_box_matches_the_data_footprint() -> None:
    from ogm_lightning.data.geometry import rectangle_mask

    for length, width, cell in ((4.6, 1.9, 1 / 3), (3.0, 1.0, 0.5)):
        mask = rectangle_mask(length, width, grid_size=128, cell_size=cell)
        rows, cols = np.nonzero(mask)
        box = viz.ego_box((128, 128), length_m=length, width_m=width, cell_size=cell)
        assert box == (rows.min(), rows.max() + 1, cols.min(), cols.max() + 1)
    with pytest.raises(TypeError):  # the footprint is the data's to state, not a viz default
        viz.ego_box((128, 128))  # type: ignore[call-arg]


def test_draw_ego_outlines_without_covering_the_footprint() -> None:
    grid = np.zeros((16, 16))
    box = (6, 9, 4, 12)
    rgb = viz.draw_ego(grid, box)
    assert np.all(rgb[5, 3:13] == viz.EGO_COLOR) and np.all(rgb[9, 3:13] == viz.EGO_COLOR)
    assert np.all(rgb[5:10, 3] == viz.EGO_COLOR) and np.all(rgb[5:10, 12] == viz.EGO_COLOR)
    assert close(rgb[6:9, 4:12].reshape(-1, 3), DARK_BLUE)  # footprint cells keep their colour
    assert close(rgb[0, 0], DARK_BLUE)


# --------------------------------------------------------------------------- layout
def test_future_steps_every_third_frame() -> None:
    assert viz.future_steps(15) == [1, 3, 6, 9, 12, 15]
    assert viz.future_steps(5) == [1, 3, 5]
    assert viz.future_steps(5, include_last=False) == [1, 3]
    assert viz.future_steps(4, every=1) == [1, 2, 3, 4]
    with pytest.raises(ConfigError):
        viz.future_steps(5, every=0)


def _sequence(h: int = 8, w: int = 10, tau: int = 5, future: int = 15):
    inputs = np.zeros((tau, h, w))
    target = np.stack([np.full((h, w), (k + 1) / future) for k in range(future)])  # step k+1
    preds = np.ones((future, h, w))
    return inputs, target, preds


def test_prediction_grid_layout_without_labels() -> None:
    h, w, sep = 8, 10, 2
    inputs, target, preds = _sequence(h, w)
    img = viz.prediction_grid(inputs, target, preds, labels=False, sep=sep)
    steps = [1, 3, 6, 9, 12, 15]
    rows, group = 3, 4 * sep
    assert img.shape == (rows * (h + sep) + sep + group, len(steps) * (w + sep) + sep, 3)
    bg = np.array(viz.BACKGROUND)
    # row 1: five input tiles (free) then background where a sixth tile would be
    y0 = sep
    for j in range(5):
        x0 = sep + j * (w + sep)
        assert close(img[y0 : y0 + h, x0 : x0 + w].reshape(-1, 3), DARK_BLUE)
    assert np.all(img[y0 : y0 + h, sep + 5 * (w + sep) :] == bg)
    # ground-truth row: column j is future step steps[j]
    y1 = y0 + h + sep + group
    for j, s in enumerate(steps):
        x0 = sep + j * (w + sep)
        ref = viz.occupancy_rgb(np.array(s / 15))
        assert np.all(img[y1 : y1 + h, x0 : x0 + w] == ref)
        assert np.all(img[y1 : y1 + h, x0 + w : x0 + w + sep] == bg)  # thin separator
    # prediction row: occupied everywhere
    y2 = y1 + h + sep
    assert close(img[y2 : y2 + h, sep : sep + w].reshape(-1, 3), YELLOW)


def test_prediction_grid_labels_models_scale_and_ego() -> None:
    inputs, target, preds = _sequence(16, 16)
    plain = viz.prediction_grid(inputs, target, preds, labels=False, scale=2)
    assert plain.shape == (3 * 34 + 2 + 8, 6 * 34 + 2, 3)
    two = viz.prediction_grid(inputs, target, {"l1": preds, "ssim": preds * 0.5}, labels=False)
    assert two.shape[0] == 4 * 18 + 2 + 8  # one row per model
    labelled = viz.prediction_grid(inputs, target, preds, title="val #3", ego=(6, 9, 4, 12))
    assert labelled.shape[0] > viz.prediction_grid(inputs, target, preds, labels=False).shape[0]
    assert labelled.shape[1] > 6 * 18 + 2  # a label column on the left
    assert np.any(np.all(labelled == viz.TEXT_COLOR, axis=-1))  # text is drawn
    assert np.any(np.all(labelled == viz.EGO_COLOR, axis=-1))


def test_prediction_grid_rgb_tiles_and_errors() -> None:
    sem = np.zeros((5, 6, 8, 8), dtype=np.float32)
    sem[:, SEMANTIC_CLASSES.index("vehicle")] = 1.0
    tiles = viz.semantic_rgb(sem)
    img = viz.prediction_grid(np.zeros((5, 8, 8)), tiles, tiles, labels=False)
    assert tuple(img[2 + 10 + 8, 2]) == (255, 255, 0)  # first GT tile, top-left cell
    with pytest.raises(ShapeError):
        viz.prediction_grid(np.zeros((5, 8, 8)), np.zeros((5, 8, 8)), np.zeros((4, 8, 8)))
    with pytest.raises(ConfigError, match="steps"):
        viz.prediction_grid(
            np.zeros((5, 8, 8)), np.zeros((5, 8, 8)), np.zeros((5, 8, 8)), steps=[7]
        )


def test_stack_images_pads_and_separates() -> None:
    a = np.zeros((4, 5, 3), np.uint8)
    b = np.zeros((2, 7, 3), np.uint8)
    out = viz.stack_images([a, b], sep=3)
    assert out.shape == (4 + 3 + 2, 7, 3)
    assert np.all(out[4:7] == viz.BACKGROUND) and np.all(out[:4, 5:] == viz.BACKGROUND)


def test_text_is_drawn_by_pillow() -> None:
    from PIL import Image, ImageDraw, ImageFont

    for scale in (1, 2):
        h, w = viz.text_size("t=1", scale)
        mask = viz.render_text("t=1", scale=scale)
        assert mask.shape == (h, w) and mask.any()
        # one line height per scale, whatever the text, so labels of a row align
        assert viz.text_size("GT", scale)[0] == h and viz.text_size("", scale) == (h, 0)
        # the same text through Pillow directly: the ink sits at the same columns
        font = ImageFont.load_default(size=10 * scale)
        ref = Image.new("L", (w + 4, 4 * h), 0)
        ImageDraw.Draw(ref).text((0, h), "t=1", fill=255, font=font)
        ref_cols = np.nonzero((np.asarray(ref) >= 128).any(axis=0))[0]
        cols = np.nonzero(mask.any(axis=0))[0]
        assert (cols.min(), cols.max()) == (ref_cols.min(), ref_cols.max())
        assert mask.sum() == (np.asarray(ref) >= 128).sum()  # nothing clipped
    assert viz.text_size("t=1", 2)[1] > viz.text_size("t=1", 1)[1]
    canvas = np.zeros((40, 60, 3), dtype=np.uint8)
    viz.put_text(canvas, "AP", 2, 3, color=(255, 0, 0))
    painted = np.all(canvas == (255, 0, 0), axis=-1)
    assert painted.any()
    assert not painted[:2].any() and not painted[:, :3].any()


# --------------------------------------------------------------------------- rollout frames and files
def test_rollout_frames(tmp_path: Path) -> None:
    inputs, target, preds = _sequence(8, 8, tau=5, future=15)
    frames = viz.rollout_frames(inputs, target, preds, labels=False)
    assert len(frames) == 20 and len({f.shape for f in frames}) == 1
    assert frames[0].shape == (8 + 4, 2 * 8 + 3 * 2, 3)  # GT | PRED side by side
    first = frames[0]
    assert np.array_equal(first[2:10, 2:10], first[2:10, 12:20])  # context: both show the input
    last = frames[-1]
    assert close(last[2:10, 12:20].reshape(-1, 3), YELLOW)
    # identical consecutive frames would be merged by the GIF writer (same playback), so make
    # every frame distinct before checking the frame count
    frames = [f.copy() for f in frames]
    for t, f in enumerate(frames):
        f[0, t] = 0
    path = viz.save_gif(tmp_path / "a" / "r.gif", frames, fps=4)
    import imageio.v3 as iio

    back = iio.imread(path, index=None)
    assert back.shape[:3] == (20, *frames[0].shape[:2])
    assert iio.immeta(path)["duration"] == 250
    labelled = viz.rollout_frames(inputs, target, {"a": preds, "b": preds})
    assert len(labelled) == 20 and labelled[0].shape[1] > 3 * 8


def test_save_png_round_trip(tmp_path: Path) -> None:
    import imageio.v3 as iio

    img = viz.occupancy_rgb(np.linspace(0, 1, 64).reshape(8, 8))
    p = viz.save_png(tmp_path / "x" / "g.png", img)
    assert np.array_equal(iio.imread(p)[..., :3], img)


def test_horizon_curve_plot() -> None:
    curves = {
        "occupancy": {
            "MSE": {"model": np.linspace(0.01, 0.03, 15), "persistence": np.full(15, 0.04)}
        },
        "vehicle": {"MSE": {"model": np.full(15, np.nan)}, "AP": {"model": np.ones(15)}},
    }
    img = viz.horizon_curve_plot(
        curves, styles={"persistence": {"linestyle": "--"}}, title="t", dpi=50
    )
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.shape[1] == pytest.approx(2 * 3.6 * 50, abs=2)
    assert img.shape[0] > 2 * 2.4 * 50
    assert (img < 250).any()  # something is drawn
    with pytest.raises(ShapeError):
        viz.horizon_curve_plot({})
