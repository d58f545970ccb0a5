"""Per-pixel losses, SSIM, composites, class-balanced weights and error messages.

The Sinkhorn losses have their own file, tests/losses/test_sinkhorn.py.
"""

from __future__ import annotations

import ast
from pathlib import Path

import kornia
import pytest
import torch
import torch.nn.functional as F
from helpers import CONFIGS

import ogm_lightning.losses
from ogm_lightning.errors import ConfigError, OGMError, ShapeError
from ogm_lightning.losses import (
    LOSS_FUNCTIONS,
    LOSSES,
    WeightedSumLoss,
    bce_loss,
    binary_cell_weights,
    build_loss,
    class_balanced_weights,
    l1_loss,
    l1l2_loss,
    l2_loss,
    loss_options,
    smooth_l1_loss,
    ssim_loss,
)

SHAPE = (2, 3, 2, 16, 16)


@pytest.fixture
def pair():
    g = torch.Generator().manual_seed(0)
    pred = torch.rand(SHAPE, generator=g, dtype=torch.float64)
    target = (torch.rand(SHAPE, generator=g, dtype=torch.float64) > 0.6).double()
    target[:, :, 1] = 0.5  # an "unknown" channel: soft targets
    return pred, target


# ---------------------------------------------------------------- per-pixel vs torch.nn.functional


def test_pixel_losses_match_torch(pair):
    p, t = pair
    torch.testing.assert_close(l1_loss(p, t), F.l1_loss(p, t))
    torch.testing.assert_close(l2_loss(p, t), F.mse_loss(p, t))
    torch.testing.assert_close(l1l2_loss(p, t), F.l1_loss(p, t) + F.mse_loss(p, t))
    torch.testing.assert_close(l1l2_loss(p, t, lam=0.3), F.l1_loss(p, t) + 0.3 * F.mse_loss(p, t))
    for delta in (1.0, 0.2):
        ref = F.smooth_l1_loss(p, t, beta=delta)
        torch.testing.assert_close(smooth_l1_loss(p, t, delta=delta), ref)
        # the paper's form: Huber_delta / delta
        torch.testing.assert_close(
            smooth_l1_loss(p, t, delta=delta), F.huber_loss(p, t, delta=delta) / delta
        )
    torch.testing.assert_close(bce_loss(p, t), F.binary_cross_entropy(p, t))


def test_bce_logits_matches_torch(pair):
    p, t = pair
    z = torch.logit(p.clamp(1e-3, 1 - 1e-3))
    torch.testing.assert_close(
        bce_loss(z, t, logits=True), F.binary_cross_entropy_with_logits(z, t)
    )
    # logits = True on scores is the same loss as probabilities through a sigmoid (away from the clamp)
    torch.testing.assert_close(
        bce_loss(z, t, logits=True), bce_loss(torch.sigmoid(z), t), rtol=1e-6, atol=1e-9
    )


def test_bce_clamps_saturated_probabilities():
    p = torch.tensor([0.0, 1.0], dtype=torch.float64).view(1, 1, 1, 1, 2)
    t = torch.tensor([1.0, 0.0], dtype=torch.float64).view(1, 1, 1, 1, 2)
    v = bce_loss(p, t, eps=1e-6)
    torch.testing.assert_close(v, -torch.log(torch.tensor(1e-6, dtype=torch.float64)))
    assert torch.isfinite(bce_loss(p.float(), t.float()))


def test_reduction_none_gives_per_frame_means(pair):
    p, t = pair
    for name, fn in LOSS_FUNCTIONS.items():
        if name.startswith("sinkhorn"):
            continue
        per_frame = fn(p, t, reduction="none")
        assert per_frame.shape == SHAPE[:3], name
        torch.testing.assert_close(per_frame.mean(), fn(p, t), msg=name)
    torch.testing.assert_close(l1_loss(p, t, reduction="none"), (p - t).abs().mean(dim=(-2, -1)))


def test_per_cell_and_per_channel_weights(pair):
    p, t = pair
    w_c = torch.tensor([2.0, 0.5], dtype=torch.float64)
    ref = ((p - t).abs() * w_c.view(1, 1, 2, 1, 1)).mean()
    torch.testing.assert_close(l1_loss(p, t, weight=w_c), ref)
    cell = torch.rand(SHAPE, dtype=torch.float64)
    torch.testing.assert_close(l2_loss(p, t, weight=cell), ((p - t) ** 2 * cell).mean())
    ref_bce = F.binary_cross_entropy(p, t, weight=cell)
    torch.testing.assert_close(bce_loss(p, t, weight=cell), ref_bce)
    # a per-frame (B, T, C, 1, 1) weight works for per-pixel losses too
    fw = torch.rand(*SHAPE[:3], 1, 1, dtype=torch.float64)
    torch.testing.assert_close(
        smooth_l1_loss(p, t, weight=fw), (F.smooth_l1_loss(p, t, reduction="none") * fw).mean()
    )


def test_binary_cell_weights():
    t = torch.tensor([0.0, 0.5, 1.0])
    torch.testing.assert_close(binary_cell_weights(t, [0.5, 1.5]), torch.tensor([0.5, 1.0, 1.5]))
    with pytest.raises(ShapeError):
        binary_cell_weights(t, [1.0, 2.0, 3.0])


# ---------------------------------------------------------------- SSIM


@pytest.mark.parametrize("window", [3, 7, 9, 15])
def test_ssim_matches_kornia(pair, window):
    p, t = pair
    B, T, C, H, W = SHAPE
    ref = kornia.losses.ssim_loss(p.reshape(B * T, C, H, W), t.reshape(B * T, C, H, W), window)
    torch.testing.assert_close(ssim_loss(p, t, window_size=window), ref)
    torch.testing.assert_close(ssim_loss(p, t, window_size=window, form="one_minus"), 2 * ref)


def test_ssim_is_per_channel(pair):
    p, t = pair
    both = ssim_loss(p, t, window_size=7, reduction="none")
    only_first = ssim_loss(p[:, :, :1], t[:, :, :1], window_size=7, reduction="none")
    torch.testing.assert_close(both[:, :, :1], only_first)


def test_ssim_form_by_hand():
    # constant grids: sigma = 0, so SSIM = (2 mu_x mu_y + c1) / (mu_x^2 + mu_y^2 + c1) exactly
    mu_x, mu_y, c1 = 0.2, 0.6, 0.01**2
    s = (2 * mu_x * mu_y + c1) / (mu_x**2 + mu_y**2 + c1)
    p = torch.full((1, 1, 1, 11, 11), mu_x, dtype=torch.float64)
    t = torch.full((1, 1, 1, 11, 11), mu_y, dtype=torch.float64)
    torch.testing.assert_close(
        ssim_loss(p, t, window_size=5), torch.tensor((1 - s) / 2, dtype=torch.float64)
    )
    torch.testing.assert_close(
        ssim_loss(p, t, window_size=5, form="one_minus"), torch.tensor(1 - s, dtype=torch.float64)
    )
    assert ssim_loss(t, t, window_size=5) < 1e-6


def test_ssim_window_as_large_as_the_grid():
    # the study's 127 on 128x128; here the largest odd window on a 16x16 grid
    p, t = torch.rand(1, 1, 1, 16, 16), torch.rand(1, 1, 1, 16, 16)
    assert torch.isfinite(ssim_loss(p, t, window_size=15))


def test_ssim_weights_are_per_channel_only(pair):
    p, t = pair
    w = torch.tensor([1.0, 3.0], dtype=torch.float64)
    per_frame = ssim_loss(p, t, window_size=7, reduction="none")
    torch.testing.assert_close(ssim_loss(p, t, window_size=7, weight=w), (per_frame * w).mean())
    with pytest.raises(ShapeError, match="not per cell"):
        ssim_loss(p, t, window_size=7, weight=torch.ones(SHAPE, dtype=torch.float64))


# ---------------------------------------------------------------- gradients on degenerate inputs


def _degenerate(shape):
    B, T, C, H, W = shape
    single = torch.zeros(shape)
    single[..., H // 2, W // 3] = 1.0
    binary = (torch.rand(shape, generator=torch.Generator().manual_seed(1)) > 0.5).float()
    return {
        "zeros": torch.zeros(shape),
        "ones": torch.ones(shape),
        "constant": torch.full(shape, 0.5),
        "single": single,
        "binary": binary,
    }


@pytest.mark.parametrize("name", sorted(set(LOSSES) - {"sinkhorn", "sinkhorn_l1"}))
def test_gradients_finite_on_degenerate_inputs(name):
    shape = (1, 2, 1, 9, 9)
    cases = _degenerate(shape)
    loss = build_loss(name, **({"window_size": 5} if name == "ssim" else {}))
    for pn, p0 in cases.items():
        for tn, t in cases.items():
            p = p0.clone().requires_grad_()
            v = loss(p, t)
            v.backward()
            assert torch.isfinite(v), (name, pn, tn)
            assert torch.isfinite(p.grad).all(), (name, pn, tn)


# ---------------------------------------------------------------- class-balanced weights


def test_class_balanced_weights_hand_worked():
    # beta = 0.9: raw weights (1 - beta) / (1 - beta**n) = 1 (n=1), 0.1 / 0.19 (n=2);
    # mean 0.763158 -> 1.310345, 0.689655
    w = class_balanced_weights([1, 2], 0.9)
    torch.testing.assert_close(w, torch.tensor([1.0 / 0.7631579, 0.5263158 / 0.7631579]))
    torch.testing.assert_close(w.mean(), torch.tensor(1.0))
    # a zero count takes the largest observed raw weight (1): raw (1, 0.526316, 1), mean 0.842105
    w0 = class_balanced_weights(torch.tensor([1, 2, 0]), 0.9)
    torch.testing.assert_close(w0, torch.tensor([1.1875, 0.625, 1.1875]))


def test_class_balanced_weights_limits():
    torch.testing.assert_close(class_balanced_weights([5, 1000, 3], 0.0), torch.ones(3))
    # beta -> 1 tends to inverse frequency
    w = class_balanced_weights([10, 1000], 1 - 1e-9)
    torch.testing.assert_close(w[0] / w[1], torch.tensor(100.0), rtol=1e-4, atol=0)
    # large counts do not underflow to equal weights or NaN
    w = class_balanced_weights([1e8, 1e3, 10], 0.9999)
    assert torch.isfinite(w).all() and w[2] > w[1] > w[0]
    for bad in (1.0, -0.1, 1.5, True):
        with pytest.raises(ConfigError, match="beta"):
            class_balanced_weights([1, 2], bad)
    with pytest.raises(ConfigError, match="zero"):
        class_balanced_weights([0, 0], 0.5)
    with pytest.raises(ConfigError, match=">= 0"):
        class_balanced_weights([3, -1], 0.5)


# ---------------------------------------------------------------- composites and config forms


def test_composite_forms_agree(pair):
    p, t = pair
    ref = ssim_loss(p, t, window_size=9) + 0.5 * l1_loss(p, t)
    forms = [
        {"ssim": 1.0, "l1": 0.5},
        {"ssim": {"weight": 1.0, "window_size": 9}, "l1": {"weight": 0.5}},
        [{"name": "ssim", "weight": 1.0, "window_size": 9}, {"name": "l1", "weight": 0.5}],
        {"name": "weighted_sum", "terms": {"ssim": 1.0, "l1": 0.5}},
    ]
    for spec in forms:
        loss = build_loss(spec)
        assert isinstance(loss, WeightedSumLoss)
        torch.testing.assert_close(loss(p, t), ref, msg=str(spec))
    parts = build_loss(forms[0]).components(p, t)
    assert set(parts) == {"ssim", "l1"}


def test_composite_repeats_weights_and_reduction(pair):
    p, t = pair
    loss = build_loss(["l1", {"name": "l1", "weight": 2.0}, {"name": "ssim", "weight": 0.0}])
    assert list(loss.losses) == ["l1", "l1_2", "ssim"]
    torch.testing.assert_close(loss(p, t), 3 * l1_loss(p, t))
    none = build_loss({"l1": 1.0, "l2": 1.0}, reduction="none")(p, t)
    assert none.shape == SHAPE[:3]
    # a weight passed at call time reaches every term
    w = torch.tensor([1.0, 0.0], dtype=torch.float64)
    torch.testing.assert_close(
        build_loss({"l1": 1.0, "ssim": 1.0})(p, t, w),
        l1_loss(p, t, weight=w) + ssim_loss(p, t, weight=w),
    )


def test_single_spec_forms(pair):
    p, t = pair
    torch.testing.assert_close(
        build_loss("ssim", window_size=7)(p, t), ssim_loss(p, t, window_size=7)
    )
    torch.testing.assert_close(
        build_loss({"name": "ssim", "window_size": 7})(p, t), ssim_loss(p, t, window_size=7)
    )
    torch.testing.assert_close(build_loss({"name": "l1", "weight": 2.0})(p, t), 2 * l1_loss(p, t))
    for name in LOSSES:
        assert build_loss(name).name == name
    assert "window_size" in loss_options("ssim") and "l1_weight" in loss_options("sinkhorn_l1")
    assert {"lam"} <= set(loss_options("l1l2")) and {"delta"} <= set(loss_options("smooth_l1"))
    assert {"blur", "scaling"} <= set(loss_options("sinkhorn"))


def test_module_matches_functional(pair):
    p, t = pair
    for name, fn in LOSS_FUNCTIONS.items():
        if name.startswith("sinkhorn"):
            continue
        torch.testing.assert_close(build_loss(name)(p, t), fn(p, t), msg=name)


# ---------------------------------------------------------------- errors


def test_unknown_names_and_options():
    with pytest.raises(ConfigError, match="unknown loss 'l3'.*l1, l1l2, l2.*ssim"):
        build_loss("l3")
    with pytest.raises(ConfigError, match="unknown loss"):
        build_loss({"ssim": 1.0, "dice": 1.0})
    with pytest.raises(ConfigError, match="unknown option 'windowsize'.*window_size"):
        build_loss("ssim", windowsize=9)
    with pytest.raises(ConfigError, match="unknown option 'blur'"):
        build_loss("l1", blur=1.0)
    with pytest.raises(ConfigError, match="only 'reduction' is shared"):
        build_loss({"ssim": 1.0}, window_size=9)


@pytest.mark.parametrize(
    "spec, match",
    [
        ({"ssim": -1.0}, "weight of term 'ssim' must be >= 0"),
        ([{"name": "l1", "weight": -0.5}], "must be >= 0"),
        ({"name": "l1", "weight": "heavy"}, "finite number"),
        ({"name": "ssim", "window_size": 8}, "odd"),
        ({"name": "ssim", "window_size": 0}, "positive odd"),
        ({"name": "ssim", "window_size": 9.0}, "positive odd"),
        ({"name": "ssim", "form": "full"}, "form must be one of"),
        ({"name": "l1l2", "lam": -1}, "lam must be >= 0"),
        ({"name": "smooth_l1", "delta": 0}, "delta must be > 0"),
        ({"name": "bce", "eps": 0.7}, "eps must be < 0.5"),
        ({"name": "bce", "logits": "yes"}, "true or false"),
        ({"name": "sinkhorn", "blur": 0}, "blur must be > 0"),
        ({"name": "sinkhorn", "blur": -0.1}, "blur must be > 0"),
        ({"name": "sinkhorn", "scaling": 1.0}, "scaling must be < 1"),
        ({"name": "sinkhorn", "backend": "keops"}, "backend must be one of"),
        ({"name": "sinkhorn_l1", "l1_weight": -2}, "l1_weight must be >= 0"),
        ({"name": "l1", "reduction": "sum"}, "reduction must be one of"),
        ([], "at least one term"),
        (3, "a name, a mapping or a list"),
    ],
)
def test_bad_options(spec, match):
    with pytest.raises(ConfigError, match=match):
        build_loss(spec)


def test_window_checked_against_grid():
    with pytest.raises(ConfigError, match="larger than the 8x8 grid"):
        build_loss("ssim", window_size=9, grid_size=8)
    with pytest.raises(ConfigError, match="larger than the 6x10 grid"):
        build_loss({"ssim": {"window_size": 7}, "l1": 1.0}, grid_size=(6, 10))
    build_loss("ssim", window_size=127, grid_size=128)
    loss = build_loss("ssim", window_size=9)
    with pytest.raises(ConfigError, match="larger than the 8x8 grid"):
        loss(torch.rand(1, 1, 1, 8, 8), torch.rand(1, 1, 1, 8, 8))
    with pytest.raises(ConfigError, match="geomloss"):
        build_loss("sinkhorn", backend="geomloss", grid_size=128)


def test_shape_errors():
    p = torch.rand(2, 1, 8, 8)
    with pytest.raises(ShapeError, match=r"\(B, T, C, H, W\)"):
        l1_loss(p, p)
    with pytest.raises(ShapeError, match="differ"):
        l1_loss(torch.rand(1, 1, 1, 8, 8), torch.rand(1, 1, 1, 8, 9))
    with pytest.raises(ShapeError, match="1-D weight is per channel"):
        l1_loss(torch.rand(1, 1, 2, 8, 8), torch.rand(1, 1, 2, 8, 8), weight=torch.ones(8))
    with pytest.raises(ShapeError, match="does not broadcast"):
        l1_loss(torch.rand(1, 1, 2, 8, 8), torch.rand(1, 1, 2, 8, 8), weight=torch.ones(3, 8, 8))
    with pytest.raises(ShapeError, match="floating"):
        l1_loss(
            torch.ones(1, 1, 1, 4, 4, dtype=torch.long), torch.ones(1, 1, 1, 4, 4, dtype=torch.long)
        )
    assert issubclass(ShapeError, OGMError) and issubclass(ConfigError, OGMError)


def test_package_imports_only_torch_numpy_kornia():
    # DESIGN: losses import torch/numpy/kornia (geomloss lazily), never Lightning or other subpackages
    allowed = {
        "torch",
        "numpy",
        "kornia",
        "__future__",
        "collections",
        "math",
        "numbers",
        "inspect",
        "typing",
        "dataclasses",
    }
    root = Path(ogm_lightning.losses.__file__).parent
    for path in sorted(root.glob("*.py")):
        tree = ast.parse(path.read_text())
        top_level = set(map(id, tree.body))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:  # relative: inside the package
                    continue
                names = [node.module or ""]
            else:
                continue
            for name in names:
                head = name.split(".")[0]
                if name in ("ogm_lightning.errors", "ogm_lightning.channels"):
                    continue
                if head == "geomloss":
                    assert id(node) not in top_level, (
                        f"{path.name}: geomloss must be imported lazily"
                    )
                    continue
                assert head in allowed, f"{path.name} imports {name}"


def test_loss_configs_are_the_named_losses():
    """configs/loss/ holds one file per registered loss, named as the loss, and each builds (the
    settings they carry are the study's: tests/study_settings.yaml, checked through the
    experiment files in tests/cli/test_study_configs.py)."""
    import yaml

    found = set()
    for path in sorted((CONFIGS / "loss").glob("*.yaml")):
        cfg = yaml.safe_load(path.read_text())
        loss = build_loss(cfg, grid_size=128)
        assert loss.name == cfg["name"] == path.stem, path.name
        found.add(path.stem)
    assert found == set(LOSSES)
