"""The package works outside a source checkout: the wheel carries the configs and the callbacks.

Slow (``pytest -m slow``): builds the wheel from a copy of the sources, installs it offline into a
temporary venv that sees this environment's site-packages (torch & co.) through a ``.pth`` file
(``--no-deps --no-index``: nothing is downloaded, no second torch), then runs the CLI from an empty
directory with no ``PYTHONPATH``. A second test does the same for an editable install.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest
from helpers import REPO, TINY_MODEL, study_rows

SOURCES = ("ogm_lightning", "callbacks", "configs", "setup.py", "pyproject.toml", "README.md")

pytestmark = pytest.mark.slow


def _sh(*cmd: str | Path, cwd: Path, env: dict[str, str] | None = None, timeout: int = 600) -> str:
    proc = subprocess.run(
        [str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )
    assert proc.returncode == 0, (
        f"{cmd} exit {proc.returncode}\nSTDOUT:\n{proc.stdout[-3000:]}\nSTDERR:\n{proc.stderr[-3000:]}"
    )
    return proc.stdout + proc.stderr


def _venv(path: Path) -> Path:
    """A venv without pip whose site-packages also reads this interpreter's site-packages."""
    _sh(sys.executable, "-m", "venv", "--without-pip", path, cwd=path.parent)
    python = path / "bin" / "python"
    site = _sh(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])", cwd=path)
    (Path(site.strip()) / "outer_env.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return python


def _clean_env(tmp: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env.update(
        WANDB_MODE="disabled",
        OGM_LIGHTNING_CACHE=str(tmp / "cache"),
        PYTHONWARNINGS="ignore",
        OMP_NUM_THREADS="1",
    )
    return env


def _where(python: Path, cwd: Path, env: dict[str, str]) -> dict[str, object]:
    code = (
        "import importlib.util, json, ogm_lightning, ogm_lightning.callbacks as c;"
        "from ogm_lightning.resources import shipped_configs_dir as d;"
        "print(json.dumps({'pkg': ogm_lightning.__file__, 'callbacks': c.__file__,"
        "'configs': str(d()), 'top_level_callbacks': importlib.util.find_spec('callbacks') is not None}))"
    )
    return json.loads(_sh(python, "-c", code, cwd=cwd, env=env).strip().splitlines()[-1])


def test_wheel_installs_offline_and_trains_from_an_empty_directory(tmp_path: Path) -> None:
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        p = REPO / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(p, src / name)
    dist = tmp_path / "dist"
    pip = (sys.executable, "-m", "pip", "--disable-pip-version-check")
    _sh(*pip, "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-w", dist, src, cwd=src)
    (wheel,) = dist.glob("ogm_lightning-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    shipped = {n for n in names if n.startswith("ogm_lightning/configs/")}
    expected = {
        f"ogm_lightning/configs/{p.relative_to(REPO / 'configs').as_posix()}"
        for p in (REPO / "configs").rglob("*.yaml")
    }
    assert expected <= shipped, sorted(expected - shipped)
    assert "ogm_lightning/callbacks/__init__.py" in names
    assert not any(n.startswith("callbacks/") for n in names), "top-level 'callbacks' installed"

    python = _venv(tmp_path / "venv")
    # --ignore-installed: the outer environment's (editable) ogm-lightning is visible, not replaced
    _sh(
        *pip,
        "--python",
        python,
        "install",
        "--no-deps",
        "--no-index",
        "--ignore-installed",
        wheel,
        cwd=tmp_path,
    )
    empty = tmp_path / "empty"
    empty.mkdir()
    env = _clean_env(tmp_path)
    where = _where(python, empty, env)
    venv_site = str(tmp_path / "venv")
    assert str(where["pkg"]).startswith(venv_site), where
    assert str(where["callbacks"]).startswith(venv_site), where
    assert str(where["configs"]).startswith(venv_site), where
    assert where["top_level_callbacks"] is False, where

    cli = (python, "-m", "ogm_lightning")
    printed = _sh(*cli, "fit", "--print_config", cwd=empty, env=env)
    assert "class_path: ogm_lightning.callbacks.PredictionGrid" in printed
    assert "max_epochs: 6" in printed  # default.yaml was applied
    study = _sh(
        *cli, "fit", "--config", "experiment/loss_study/ssim", "--print_config", cwd=empty, env=env
    )
    row = study_rows()["loss_study/ssim"]
    assert f"window_size: {row['loss']['window_size']}" in study
    assert f"group: {row['group']}" in study
    # val holds the 4 sequences that the default PredictionGrid draws
    small = [
        f"--data.synthetic.{k}={n}"
        for k, n in (("train", 2), ("val", 4), ("test", 2), ("test_long", 2))
    ]
    fit = _sh(
        *cli,
        "fit",
        *TINY_MODEL,
        *small,
        "--trainer.fast_dev_run=true",
        "--trainer.logger=false",
        "--run_dir=run",
        cwd=empty,
        env=env,
    )
    assert "run directory: run" in fit and "Traceback" not in fit
    assert (empty / "run").is_dir()
    assert not (empty / "configs").exists()


def test_editable_install_maps_callbacks_into_the_package(tmp_path: Path) -> None:
    python = _venv(tmp_path / "venv")
    pip = (sys.executable, "-m", "pip", "--disable-pip-version-check", "--python", python)
    _sh(
        *pip, "install", "--no-deps", "--no-build-isolation", "--no-index", "-e", REPO, cwd=tmp_path
    )
    empty = tmp_path / "empty"
    empty.mkdir()
    where = _where(python, empty, _clean_env(tmp_path))
    assert where["pkg"] == str(REPO / "ogm_lightning" / "__init__.py"), where
    assert where["callbacks"] == str(REPO / "callbacks" / "__init__.py"), where
    assert where["configs"] == str(REPO / "configs"), where
    assert where["top_level_callbacks"] is False, where
