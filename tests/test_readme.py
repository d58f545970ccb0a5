"""The README's quick start and .ci/run stay in agreement."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def test_ci_runs_the_readme_test_command_verbatim() -> None:
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    marker = next(i for i, line in enumerate(ci) if "README:test-command" in line)
    command = ci[marker + 1].strip()
    readme = (REPO / "README.md").read_text()
    assert command in readme
    assert "pytest" in command and "torch==2.13.0" in command


def test_readme_quick_start_runs_fit() -> None:
    readme = (REPO / "README.md").read_text()
    assert "python -m ogm_lightning fit\n" in readme
