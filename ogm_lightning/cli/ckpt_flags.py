"""``--model.X`` flags against a checkpoint's hyper-parameters (used by
:class:`~ogm_lightning.cli.lightning_cli.OGMCLI` under ``--ckpt_path``)."""

from __future__ import annotations

import copy
import json
from typing import Any

from ogm_lightning.errors import ConfigError

__all__ = [
    "EVAL_ONLY_MODEL_ARGS",
    "explicit_model_keys",
    "explicit_model_values",
    "reconcile_model_flags",
]

#: model arguments that only change how a trained model is evaluated: given with ``--ckpt_path``
#: to ``validate``/``test``/``predict`` they are applied, not overridden by the checkpoint's
EVAL_ONLY_MODEL_ARGS = ("test_horizons", "test_baseline", "ap_thresholds")


def explicit_model_keys(argv: list[str]) -> list[str]:
    """The dotted keys of the ``--model.X`` flags in ``argv`` (``backbone.num_hidden``)."""
    keys: list[str] = []
    for arg in argv:
        if arg.startswith("--model."):
            key = arg[len("--model.") :].partition("=")[0]
            for suffix in (".init_args", ".class_path"):
                key = key.replace(suffix, "")
            if key and key not in keys:
                keys.append(key)
    return keys


def _get_dotted(node: Any, key: str) -> Any:
    for part in key.split("."):
        if node is None:
            return None
        if hasattr(node, "init_args") and not hasattr(node, part) and node.init_args is not None:
            node = node.init_args
        node = node.get(part) if hasattr(node, "get") else getattr(node, part, None)
    return node


def _set_dotted(node: Any, key: str, value: Any) -> None:
    *parents, last = key.split(".")
    for part in parents:
        node = node.get(part) if hasattr(node, "get") else getattr(node, part)
        if hasattr(node, "init_args") and node.init_args is not None and part != "init_args":
            node = node.init_args if not hasattr(node, last) else node
    node[last] = value


def _plain(value: Any) -> Any:
    """A comparable plain form of a parsed value (Namespaces and dataclasses become dicts)."""
    import dataclasses

    from jsonargparse import Namespace

    from ogm_lightning.training.head_config import Heads

    if isinstance(value, Heads):
        value = value.to_config()
    if isinstance(value, Namespace):
        value = value.as_dict()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = dataclasses.asdict(value)
    if isinstance(value, dict):
        value = value.get("init_args", value) if "class_path" in value else value
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def explicit_model_values(model: Any, keys: list[str]) -> dict[str, Any]:
    """Deep copies of the values the parsed ``model`` config holds at the dotted ``keys``."""
    return {k: copy.deepcopy(_get_dotted(model, k)) for k in keys}


def reconcile_model_flags(
    subcommand: str, model: Any, before: dict[str, Any], ckpt_path: Any
) -> None:
    """Compare the ``--model.X`` flags (``before``: key → value given) with ``model`` after the
    checkpoint's hyper-parameters were applied.

    Evaluation-only arguments (:data:`EVAL_ONLY_MODEL_ARGS`) under ``validate``, ``test`` and
    ``predict`` are put back to the flag's value; any other flag that differs is rejected.

    Raises:
        ConfigError: naming the flag, both values and the checkpoint ``ckpt_path``.
    """
    for key, given in before.items():
        after = _get_dotted(model, key)
        if _plain(after) == _plain(given):
            continue
        if subcommand != "fit" and key.split(".")[0] in EVAL_ONLY_MODEL_ARGS:
            _set_dotted(model, key, given)
            continue
        raise ConfigError(
            f"--model.{key} {json.dumps(_plain(given))} differs from the value "
            f"{json.dumps(_plain(after))} stored in the checkpoint {ckpt_path}; the "
            f"checkpoint's value wins (its weights were trained with it). Drop the flag, or "
            f"train a new model without --ckpt_path"
        )
