"""cli.ckpt_flags: the --model.X flags against the values a checkpoint sets."""

import pytest

from ogm_lightning.cli.ckpt_flags import (
    explicit_model_keys,
    explicit_model_values,
    reconcile_model_flags,
)
from ogm_lightning.errors import ConfigError


def _model() -> dict:
    return {"lr": 0.01, "test_horizons": [5, 15], "backbone": {"num_hidden": [8, 8]}}


def test_explicit_keys_drop_init_args_and_values():
    argv = ["fit", "--model.backbone.init_args.num_hidden=[4]", "--model.lr", "0.1", "--x=1"]
    assert explicit_model_keys(argv) == ["backbone.num_hidden", "lr"]


def test_same_values_pass_and_eval_only_flags_are_put_back():
    model = _model()
    before = explicit_model_values(model, ["lr", "test_horizons"])
    before["test_horizons"] = [5]
    reconcile_model_flags("test", model, before, "x.ckpt")
    assert model["test_horizons"] == [5] and model["lr"] == 0.01


def test_a_differing_training_flag_names_flag_values_and_checkpoint():
    model = _model()
    before = {"backbone.num_hidden": [4]}
    with pytest.raises(
        ConfigError, match=r"--model\.backbone\.num_hidden \[4\] differs .* \[8, 8\] .* x\.ckpt"
    ):
        reconcile_model_flags("test", model, before, "x.ckpt")
    with pytest.raises(ConfigError, match="test_horizons"):  # under fit nothing is eval-only
        reconcile_model_flags("fit", model, {"test_horizons": [5]}, "x.ckpt")

