"""Everything the README promises is importable from the top level, and the layering holds."""

from __future__ import annotations

import ast
from pathlib import Path

import ogm_lightning

PKG = Path(ogm_lightning.__file__).parent


def test_public_names_import() -> None:
    for name in ogm_lightning.__all__:
        assert getattr(ogm_lightning, name) is not None, name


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
            for o in ("models", "losses", "metrics", "data", "task", "cli")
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
