"""Where the shipped YAML configs live, and how a config name or path is resolved.

The repository keeps its configs in the top-level ``configs/`` folder; an installed package carries
the same files as ``ogm_lightning/configs`` (package data). Names are paths relative to that
folder, with or without ``.yaml`` (``experiment/study_gpu``, ``loss/l1.yaml``), so ``l1`` in
``loss/``, ``heads/`` and ``experiment/…`` never collide.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ogm_lightning.errors import ConfigError

_PACKAGE_DIR = Path(__file__).resolve().parent


def shipped_configs_dir() -> Path:
    """The folder of the shipped configs: ``ogm_lightning/configs`` when installed, else the
    checkout's top-level ``configs/``."""
    for candidate in (_PACKAGE_DIR / "configs", _PACKAGE_DIR.parent / "configs"):
        if (candidate / "default.yaml").is_file():
            return candidate
    raise ConfigError(
        f"the shipped configs were not found (looked in {_PACKAGE_DIR / 'configs'} and "
        f"{_PACKAGE_DIR.parent / 'configs'}); reinstall ogm-lightning"
    )


def resolve_config(name: str | Path) -> Path:
    """A config file from a path (absolute, or relative to the working directory) or from a name
    relative to :func:`shipped_configs_dir` (``.yaml`` may be left out).

    Raises :class:`~ogm_lightning.errors.ConfigError` listing where it looked.
    """
    path = Path(name)
    if path.is_file():
        return path
    root = shipped_configs_dir()
    rel = Path(*path.parts[1:]) if path.parts and path.parts[0] == "configs" else path
    tried = [path]
    for cand in (root / rel, root / rel.with_suffix(".yaml") if rel.suffix == "" else None):
        if cand is not None:
            tried.append(cand)
            if cand.is_file():
                return cand
    raise ConfigError(
        f"config {str(name)!r} not found (looked in {', '.join(str(t) for t in tried)}); "
        f"shipped configs are named relative to {root}, e.g. 'experiment/study_gpu'"
    )


def is_config_ref(value: object) -> bool:
    """A string (or path) that names a config file rather than a loss or preset name:
    it holds a ``/`` (``loss/ssim``, ``configs/loss/ssim.yaml``) or ends in ``.yaml``/``.yml``."""
    if isinstance(value, Path):
        return True
    return isinstance(value, str) and ("/" in value or value.endswith((".yaml", ".yml")))


def load_yaml(path: Path) -> Any:
    """The content of a YAML file; invalid YAML is a :class:`ConfigError` naming the file."""
    import yaml

    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML ({e})") from None


def resolve_loss_ref(loss: Any, where: str) -> Any:
    """A head's ``loss`` value with a config reference (:func:`is_config_ref`) replaced by the
    file's content: a loss name, a mapping or a list. Anything else is returned unchanged.

    The one resolver of loss files, used by
    :class:`~ogm_lightning.training.head_config.Heads` and
    :class:`~ogm_lightning.training.head_config.HeadConfig`.
    """
    if not is_config_ref(loss):
        return loss
    path = resolve_config(loss)
    spec = load_yaml(path)
    if not isinstance(spec, (str, dict, list)):
        raise ConfigError(
            f"{where}.loss: {path} must hold a loss name, a mapping or a list, "
            f"got {type(spec).__name__}"
        )
    return spec
