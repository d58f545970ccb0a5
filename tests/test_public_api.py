"""Everything the README promises is importable from the top level, and the layering holds."""

from __future__ import annotations

import ast
from pathlib import Path

import ogm_lightning

PKG = Path(ogm_lightning.__file__).parent


# What the README documents for each public name: the base class it subclasses, or the leading
# parameters of its signature (the names a caller passes).
MODULES = (
    "PredRNNpp", "ConvLSTM", "PredRNN", "PredRNNv2", "SimVP", "TAU", "AAConvLSTM",
    "CausalLSTMCell", "GHU", "OutputMode",
)  # fmt: skip
LOSS_MODULES = ("SSIMLoss", "SinkhornLoss", "SinkhornL1Loss", "WeightedSumLoss")
METRICS = ("MSE", "ImageSimilarity", "AveragePrecision", "Accuracy")
DATACLASSES = ("HeadConfig", "HeadSpec", "SyntheticConfig")
ERRORS = ("ConfigError", "DataError", "ShapeError")
FUNCTIONS = {
    "build_loss": ("spec",),
    "build_metric_collection": ("channels", "horizons"),
    "class_balanced_weights": ("counts", "beta"),
    "ssim_loss": ("pred", "target"),
    "sinkhorn_loss": ("pred", "target"),
    "generate_dataset": ("cfg", "out_dir"),
    "validate_dataset": ("root",),
    "load_manifest": ("root",),
    "build_output_mode": ("mode", "activations", "head_channels", "input_channels"),
    "warp_frames": ("frames", "flow"),
    "ego_motion_baseline": ("context", "horizon"),
    "extrapolate_poses": ("context_poses", "horizon"),
}
OTHERS = (
    "BackboneFactory",
    "LOSSES",
    "MODELS",
    "ScheduledSampling",
    "OGMTask",
    "Heads",
    "OGMDataModule",
    "SequenceBatch",
    "OGMError",
)


def test_public_names_are_the_documented_kinds() -> None:
    import dataclasses
    import inspect

    import lightning as L
    import torch.nn as nn
    import torchmetrics

    groups = (MODULES, LOSS_MODULES, METRICS, DATACLASSES, ERRORS, tuple(FUNCTIONS), OTHERS)
    assert sorted(n for g in groups for n in g) == ogm_lightning.__all__  # every name checked
    for name in (*MODULES, *LOSS_MODULES):
        assert issubclass(getattr(ogm_lightning, name), nn.Module), name
    for name in METRICS:
        assert issubclass(getattr(ogm_lightning, name), torchmetrics.Metric), name
    for name in DATACLASSES:
        assert dataclasses.is_dataclass(getattr(ogm_lightning, name)), name
    for name in ERRORS:
        assert issubclass(getattr(ogm_lightning, name), ogm_lightning.OGMError), name
    assert issubclass(ogm_lightning.OGMError, Exception)
    assert issubclass(ogm_lightning.OGMTask, L.LightningModule)
    assert issubclass(ogm_lightning.OGMDataModule, L.LightningDataModule)
    assert inspect.isclass(ogm_lightning.ScheduledSampling)
    for name, leading in FUNCTIONS.items():
        fn = getattr(ogm_lightning, name)
        assert inspect.isfunction(fn), name
        params = list(inspect.signature(fn).parameters)
        assert tuple(params[: len(leading)]) == leading, (name, params)
    # the loss registry maps every documented loss name to something build_loss builds
    documented = {"l1", "l2", "l1l2", "smooth_l1", "bce", "ssim", "sinkhorn", "sinkhorn_l1"}
    assert documented <= set(ogm_lightning.LOSSES)
    for loss in documented:
        assert isinstance(ogm_lightning.build_loss(loss), nn.Module), loss
    assert isinstance(ogm_lightning.build_loss("ssim"), ogm_lightning.SSIMLoss)


def test_unknown_public_name_raises_attribute_error() -> None:
    import pytest

    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        ogm_lightning.Nope  # noqa: B018


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def test_models_losses_metrics_viz_never_import_lightning_or_each_other() -> None:
    layers = ("models", "losses", "metrics", "viz")
    files = {name: sorted((PKG / name).glob("*.py")) for name in layers}
    assert all(files.values()), files
    for layer, paths in files.items():
        others = {
            f"ogm_lightning.{o}"
            for o in ("models", "losses", "metrics", "data", "training", "cli")
            if o != layer
        }
        for path in paths:
            for mod in _imports(path):
                assert not mod.startswith(("lightning", "pytorch_lightning")), (
                    f"{path.name} imports {mod}"
                )
                assert not any(mod == o or mod.startswith(o + ".") for o in others), (
                    f"{path} imports {mod}"
                )


def test_evaluation_report_data_studies_never_import_lightning() -> None:
    # the evaluation core, the tables, the data (but its DataModule) and the toy studies run
    # without Lightning; the evaluation core sits below training and the CLI
    paths = [
        p
        for layer in ("evaluation", "report", "data", "studies")
        for p in sorted((PKG / layer).rglob("*.py"))
        if p.relative_to(PKG).as_posix() != "data/datamodule.py"
    ]
    assert any(p.parent.name == "evaluation" for p in paths), paths
    above = ("ogm_lightning.training", "ogm_lightning.cli", "ogm_lightning.callbacks")
    for path in paths:
        for mod in _imports(path):
            assert not mod.startswith(("lightning", "pytorch_lightning")), f"{path} imports {mod}"
            if "evaluation" in path.parts:
                assert not any(mod == a or mod.startswith(a + ".") for a in above), (
                    f"{path} imports {mod}"
                )


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _top_level_imports(path: Path, modules: set[str]) -> set[str]:
    """Modules imported by the statements that run at import time (not inside functions):
    ``from pkg import sub`` names the submodule ``pkg.sub``, ``from mod import name`` ``mod``."""
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            subs = {f"{node.module}.{a.name}" for a in node.names} & modules
            out.update(subs or {node.module})
    return out


def test_training_never_imports_cli() -> None:
    for path in sorted((PKG / "training").rglob("*.py")):
        for mod in _imports(path):
            assert not (mod == "ogm_lightning.cli" or mod.startswith("ogm_lightning.cli.")), (
                f"{path} imports {mod}"
            )


def test_the_package_root_holds_at_most_four_modules() -> None:
    loose = sorted(p.stem for p in PKG.glob("*.py") if not p.stem.startswith("__"))
    assert len(loose) <= 4, loose


def test_no_import_cycles_at_import_time() -> None:
    files = {_module_name(p): p for p in PKG.rglob("*.py")}
    graph = {
        name: {m for m in _top_level_imports(path, set(files)) if m in files and m != name}
        for name, path in files.items()
    }
    # Tarjan's strongly connected components: every one must be a single module
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_no_argparse_outside_cli() -> None:
    """Command lines are declared in ``cli/`` only (jsonargparse, from the library signatures)."""
    for path in sorted(PKG.rglob("*.py")):
        if path.relative_to(PKG).parts[0] == "cli":
            continue
        for mod in _imports(path):
            assert mod != "argparse" and not mod.startswith("argparse."), f"{path} imports {mod}"
