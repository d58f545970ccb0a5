"""The command line: ``python -m ogm_lightning <subcommand>``.

Lightning subcommands (:mod:`ogm_lightning.cli.lightning_cli`): ``fit``, ``validate``, ``test``,
``predict``. Project subcommands (:mod:`ogm_lightning.cli.project`): ``prepare`` (write a data
set), ``data check|stats``, ``score``, ``report``, ``render``, ``toy``, ``ablate``.
``python -m ogm_lightning --help`` lists them all, one line each, without importing torch.

Errors a user can cause (:class:`~ogm_lightning.errors.OGMError`) are printed as one message,
without a traceback, and exit with status 2. Deprecation warnings that the libraries below raise
about their own code are hidden (:func:`quiet_library_deprecations`).
"""

from __future__ import annotations

import os
import sys
import warnings

from ogm_lightning.cli.project import COMMANDS, PROG

#: one-line help of the Lightning subcommands
LIGHTNING_COMMANDS = {
    "fit": "train a model; checkpoints, media and W&B run in --run_dir",
    "validate": "evaluate a model on the val split",
    "test": "evaluate on the test splits: metrics table and horizon curves",
    "predict": "predict the test split with a trained model",
}


def overview() -> str:
    """The top-level help: usage, then every subcommand with one line."""
    commands = {**LIGHTNING_COMMANDS, **COMMANDS}
    width = max(map(len, commands)) + 2
    lines = [
        f"usage: {PROG} [-h] <subcommand> ...",
        "",
        "Occupancy grid map prediction with PyTorch Lightning.",
        "",
        "subcommands:",
        *(f"  {name:<{width}}{text}" for name, text in commands.items()),
        "",
        f"`{PROG} <subcommand> --help` lists the options of one subcommand.",
    ]
    return "\n".join(lines)


#: the libraries whose own deprecation warnings a user of the CLI cannot act on
LIBRARIES = (
    "lightning", "lightning_fabric", "lightning_utilities", "pytorch_lightning", "torch",
    "torchmetrics", "kornia", "geomloss", "wandb", "jsonargparse", "numpy", "scipy", "h5py",
)  # fmt: skip
_DEPRECATIONS = (DeprecationWarning, PendingDeprecationWarning, FutureWarning)


def quiet_library_deprecations() -> None:
    """Hide the deprecation warnings that :data:`LIBRARIES` raise from a call in their own code,
    such as torch's ``isinstance(treespec, LeafSpec)`` deprecation raised inside Lightning.

    A warning is filtered by the module it is attributed to: a deprecated call made by
    ``ogm_lightning``, its callbacks or a user's module still shows. A ``-W`` or ``PYTHONWARNINGS``
    option that covers deprecations (``error``, ``default::FutureWarning``, …) turns the filter
    off.
    """
    names = {c.__name__ for c in _DEPRECATIONS} | {"", "Warning"}
    if any(f"{opt}::".split(":")[2].strip() in names for opt in sys.warnoptions):
        return
    module = rf"({'|'.join(LIBRARIES)})(\.|$)"
    for category in _DEPRECATIONS:
        warnings.filterwarnings("ignore", category=category, module=module)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    given = argv
    argv = list(sys.argv[1:] if argv is None else argv)
    # W&B must know it is offline before it is imported anywhere.
    os.environ.setdefault("WANDB_MODE", "offline")
    quiet_library_deprecations()
    from ogm_lightning.errors import OGMError

    try:
        if not argv or argv[0] in ("-h", "--help"):
            print(overview(), file=sys.stdout if argv else sys.stderr)
            return 0 if argv else 2
        if argv[0] in COMMANDS:
            from ogm_lightning.cli.project import run_project_command

            return run_project_command(argv)
        from ogm_lightning.cli.lightning_cli import run_cli

        run_cli(None if given is None else argv)
        return 0
    except OGMError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # e.g. `data stats DIR | head`: the reader left; do not print a traceback
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115
        return 0
