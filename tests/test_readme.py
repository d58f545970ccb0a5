"""The README's commands: the quick start is what .ci/run runs and it trains; every config it names
resolves; every `fit` command it shows parses; every subcommand of the CLI is in its table."""

from __future__ import annotations

import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest
from helpers import REPO, TINY_MODEL

README = (REPO / "README.md").read_text()
PROG = "python -m ogm_lightning"


def _quick_start() -> tuple[str, str]:
    """The two commands of the README's quick start: (train, test)."""
    section = README.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```bash\n(.*?)\n```", section, flags=re.S)
    assert len(blocks) == 2 and all("\n" not in b for b in blocks), blocks
    return blocks[0].strip(), blocks[1].strip()


def _ci_test_command() -> str:
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    marker = next(i for i, line in enumerate(ci) if "README:test-command" in line)
    return ci[marker + 1].strip()


def _commands() -> list[str]:
    """Every full `python -m ogm_lightning ...` command of the README: the lines of its bash blocks
    (backslash continuations joined, comments cut) and the backticked commands of its tables."""
    found = []
    for block in re.findall(r"```bash\n(.*?)\n```", README, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("  #", 1)[0].strip()
            if PROG in line:
                found.append(PROG + line.split(PROG, 1)[1])  # the quick start's last step
    found += re.findall(rf"`({re.escape(PROG)} [^`]+)`", README)
    return found


def _is_placeholder(word: str) -> bool:
    """`NAME`, `MY_RUN.yaml`, `runs/<run>/...`: upper-case words and <...> stand for the reader's."""
    return bool(re.search(r"[A-Z<]", word))


def _fit_commands() -> list[str]:
    """The README's `fit` commands without a placeholder."""
    return [c for c in _commands() if shlex.split(c)[3:4] == ["fit"] and not _is_placeholder(c)]


def test_ci_runs_the_readme_test_command_verbatim() -> None:
    _, test = _quick_start()
    assert _ci_test_command() == test


def test_readme_quick_start_runs_fit(tiny_dataset: Path, tmp_path: Path, monkeypatch) -> None:
    """The quick start's fit command, as written (no config given: the shipped default), trains
    one fast_dev_run step from an empty directory (tiny model and data added)."""
    from ogm_lightning.cli import main

    train, _ = _quick_start()
    argv = shlex.split(train.rsplit("&&", 1)[1])
    assert argv[:3] == ["python", "-m", "ogm_lightning"]
    monkeypatch.chdir(tmp_path)
    extra = [
        f"--data.root={tiny_dataset}",
        *TINY_MODEL,
        "--trainer.fast_dev_run=true",
        "--trainer.logger=false",
        f"--run_dir={tmp_path / 'run'}",
    ]
    assert main([*argv[3:], *extra]) == 0
    assert list(tmp_path.iterdir()) == [tmp_path / "run"]


def test_every_config_the_readme_names_exists() -> None:
    from ogm_lightning.resources import resolve_config

    names = {n for n in re.findall(r"--config[ =]([^\s`|]+)", README) if not _is_placeholder(n)}
    assert {"experiment/study_gpu", "experiment/loss_study/sinkhorn_l1", "trainer/csv"} <= names
    for name in sorted(names):
        assert resolve_config(name).is_file(), name


def test_every_head_preset_the_readme_names_exists() -> None:
    from ogm_lightning.training.head_config import head_preset

    presets = set(re.findall(r"--model\.heads (\w+)", README))
    presets |= set(re.findall(r"\{preset: (\w+)", README))
    assert presets
    for name in sorted(presets):
        assert head_preset(name), name


def test_every_subcommand_is_in_the_commands_table() -> None:
    from ogm_lightning.cli import COMMANDS, LIGHTNING_COMMANDS

    section = README.split("## Commands", 1)[1].split("\n## ", 1)[0]
    listed = set(re.findall(r"^\| `(\w+)", section, flags=re.M))
    assert set(LIGHTNING_COMMANDS) | set(COMMANDS) <= listed


@pytest.mark.parametrize("command", _fit_commands())
def test_every_fit_command_of_the_readme_parses(command: str) -> None:
    """`--print_config` resolves the command's configs and flags through the real CLI."""
    from ogm_lightning.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as done:
        main([*shlex.split(command)[3:], "--print_config"])
    assert done.value.code == 0, out.getvalue()[-2000:]
    assert "model:" in out.getvalue()


def _project_commands() -> list[str]:
    """The README's and docs/data.md's project commands (prepare, data, report, ...) of their bash
    blocks, without a shell redirection; those that read a config file are left out."""
    from ogm_lightning.cli import COMMANDS

    found = []
    for text in (README, (REPO / "docs" / "data.md").read_text()):
        for block in re.findall(r"```bash\n(.*?)\n```", text, flags=re.S):
            for line in block.replace("\\\n", " ").splitlines():
                line = line.split("  #", 1)[0].split(" > ", 1)[0].strip()
                if line.startswith(PROG) and "--config" not in line:
                    if shlex.split(line)[3:4] and shlex.split(line)[3] in COMMANDS:
                        found.append(line)
    return found


def test_the_docs_show_project_commands() -> None:
    assert {shlex.split(c)[3] for c in _project_commands()} >= {"prepare", "data", "report"}


@pytest.mark.parametrize("command", _project_commands())
def test_every_project_command_of_the_docs_parses(command: str) -> None:
    """`--print_config` parses the command's options through the real CLI (lists stay lists)."""
    import yaml

    from ogm_lightning.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as done:
        main([*shlex.split(command)[3:], "--print_config"])
    assert done.value.code == 0, out.getvalue()[-2000:]
    config = yaml.safe_load(out.getvalue())
    for key in ("paths", "sources", "channels", "run_dirs", "names"):
        value = config.get(key)
        assert not (isinstance(value, str) and value.startswith("[")), (key, value)
