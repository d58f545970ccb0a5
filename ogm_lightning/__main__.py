"""Entry point: ``python -m ogm_lightning <subcommand>``.

Lightning subcommands (LightningCLI): ``fit``, ``validate``, ``test``, ``predict``.
Project subcommands: ``prepare`` (write a data set), ``data check|stats`` (validate / class table),
``report`` (join the test tables of several runs), ``toy`` (the study's toy experiments),
``ablate`` (run an ablation file's runs one after another, then their table).

Errors a user can cause (:class:`~ogm_lightning.errors.OGMError`) are printed as one message,
without a traceback, and exit with status 2.
"""

from __future__ import annotations

import os
import sys

PROJECT_COMMANDS = ("prepare", "data", "report", "toy", "ablate")


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    given = argv
    argv = list(sys.argv[1:] if argv is None else argv)
    # W&B must know it is offline before it is imported anywhere.
    os.environ.setdefault("WANDB_MODE", "offline")
    from ogm_lightning.errors import OGMError

    try:
        if argv and argv[0] in PROJECT_COMMANDS:
            from ogm_lightning.commands import run_project_command

            return run_project_command(argv)
        from ogm_lightning.cli import run_cli

        # None lets LightningCLI read sys.argv itself (it warns when given both)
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


if __name__ == "__main__":
    sys.exit(main())
