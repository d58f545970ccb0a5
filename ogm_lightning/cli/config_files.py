"""Config names of the Lightning subcommands: ``--config NAME`` resolves shipped config names
before jsonargparse reads the arguments."""

from __future__ import annotations

from ogm_lightning.resources import resolve_config, shipped_configs_dir

SUBCOMMANDS = ("fit", "validate", "test", "predict")
#: the shipped configs applied before any --config, in order (the default network and the
#: callbacks list each have one home)
DEFAULT_CONFIGS = ("default.yaml", "backbone/predrnnpp_cpu.yaml", "trainer/callbacks.yaml")


def _config_file(value: str) -> str:
    """A ``--config`` value: a path or a shipped config name (``experiment/study_gpu``) as a path;
    an inline YAML/JSON config unchanged."""
    stripped = value.lstrip()
    if stripped.startswith(("{", "[")) or "\n" in value:
        return value
    return str(resolve_config(value))


def prepare_args(args: list[str]) -> list[str]:
    """The command-line arguments with every ``--config``/``-c`` value resolved to a file
    (shipped config names such as ``experiment/study_gpu`` or ``loss/l1``); the rest unchanged.

    Raises:
        ConfigError: a config name that is neither a file nor a shipped config.
    """
    out: list[str] = []
    i = 0
    while i < len(args):
        arg = args[i]
        key, eq, value = arg.partition("=")
        if key in ("-c", "--config") and not eq and i + 1 < len(args):
            value, i = args[i + 1], i + 1
            eq = "="
        out.append(f"{key}={_config_file(value)}" if key in ("-c", "--config") and eq else arg)
        i += 1
    return out


def default_config_files() -> list[str]:
    """The shipped configs every Lightning subcommand starts from (:data:`DEFAULT_CONFIGS`)."""
    root = shipped_configs_dir()
    return [str(root / name) for name in DEFAULT_CONFIGS]
