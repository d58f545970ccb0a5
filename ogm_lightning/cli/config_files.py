"""Config pre-processing of the Lightning subcommands: shipped config names, head presets and
loss file references are resolved before jsonargparse reads the arguments."""

from __future__ import annotations

import atexit
import copy
import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

import yaml

from ogm_lightning.errors import ConfigError
from ogm_lightning.resources import (
    is_config_ref,
    load_yaml,
    resolve_config,
    resolve_loss_ref,
    shipped_configs_dir,
)

SUBCOMMANDS = ("fit", "validate", "test", "predict")
#: the shipped configs applied before any --config, in order (the default network and the
#: callbacks list each have one home)
DEFAULT_CONFIGS = ("default.yaml", "backbone/predrnnpp_cpu.yaml", "trainer/callbacks.yaml")


def head_preset(name: str) -> list[dict[str, Any]]:
    """The head list of a preset: ``model.heads`` of ``configs/heads/<name>.yaml`` (a path or a
    name relative to the shipped configs also works)."""
    path = resolve_config(name if is_config_ref(name) else f"heads/{name}")
    heads = ((load_yaml(path) or {}).get("model") or {}).get("heads")
    if not isinstance(heads, list) or not all(isinstance(h, dict) for h in heads):
        raise ConfigError(f"{path}: head preset {name!r} must set model.heads to a list of heads")
    return heads


def expand_heads(heads: Any, where: str = "model.heads") -> Any:
    """Resolve head presets and loss file references in a ``model.heads`` value.

    * ``"separate"``: the preset's list (``configs/heads/separate.yaml``);
    * ``{preset: occupancy, loss: loss/bce, activation: sigmoid}``: the preset's list with the
      other keys set on every one of its heads;
    * a list: kept, each head's ``loss`` file reference (``loss/ssim``) replaced by its content.
    """
    if isinstance(heads, str):
        heads = head_preset(heads)
    elif isinstance(heads, dict) and "preset" in heads:
        fields = {k: v for k, v in heads.items() if k != "preset"}
        heads = [{**h, **copy.deepcopy(fields)} for h in head_preset(str(heads["preset"]))]
    if not isinstance(heads, list):
        return heads
    out = []
    for i, h in enumerate(heads):
        if isinstance(h, dict) and "loss" in h:
            h = {**h, "loss": resolve_loss_ref(h["loss"], f"{where}[{i}]")}
        out.append(h)
    return out


_tmpdir: list[str] = []


def _write_temp_config(cfg: Any, like: Path) -> str:
    if not _tmpdir:
        _tmpdir.append(tempfile.mkdtemp(prefix="ogm_lightning-config-"))
        atexit.register(shutil.rmtree, _tmpdir[0], True)
    path = Path(_tmpdir[0]) / f"{len(list(Path(_tmpdir[0]).iterdir())):02d}-{like.name}"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return str(path)


def _prepare_config_file(value: str) -> str:
    """A ``--config`` value: a path or a shipped config name, with head presets and loss file
    references resolved (then written to a temporary copy)."""
    stripped = value.lstrip()
    if stripped.startswith(("{", "[")) or "\n" in value:
        return value  # an inline YAML/JSON config
    path = resolve_config(value)
    cfg = load_yaml(path)
    if not isinstance(cfg, dict):
        return str(path)
    model = cfg.get("model")
    if not (isinstance(model, dict) and "heads" in model):
        return str(path)
    heads = expand_heads(model["heads"], f"{path}: model.heads")
    if heads == model["heads"]:
        return str(path)
    return _write_temp_config({**cfg, "model": {**model, "heads": heads}}, path)


def prepare_args(args: list[str]) -> list[str]:
    """Rewrite command-line arguments before jsonargparse sees them.

    ``--config NAME`` resolves shipped config names (``experiment/study_gpu``, ``loss/l1``) and
    head presets inside the file; ``--model.heads NAME`` (or a ``{preset: ...}`` mapping) becomes
    the preset's list.
    """
    out: list[str] = []
    i = 0
    while i < len(args):
        arg = args[i]
        key, eq, value = arg.partition("=")
        if key in ("-c", "--config", "--model.heads") and not eq and i + 1 < len(args):
            value, i = args[i + 1], i + 1
            eq = "="
        if key in ("-c", "--config") and eq:
            out.append(f"{key}={_prepare_config_file(value)}")
        elif key == "--model.heads" and eq:
            parsed = yaml.safe_load(value) if value.strip() else value
            if isinstance(parsed, (str, dict)):
                value = json.dumps(expand_heads(parsed, "--model.heads"))
            out.append(f"{key}={value}")
        else:
            out.append(arg)
        i += 1
    return out


def default_config_files() -> list[str]:
    """The shipped configs every Lightning subcommand starts from (:data:`DEFAULT_CONFIGS`)."""
    root = shipped_configs_dir()
    return [str(root / name) for name in DEFAULT_CONFIGS]
