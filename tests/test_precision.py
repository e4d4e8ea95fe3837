"""``--policy.dtype=auto``: bf16 where the device multiplies it natively, fp32 elsewhere."""

import json
import logging

import pytest
import torch
from helpers import tiny_policy

from lerobot_patchwam.core import precision
from lerobot_patchwam.patchwam.configuration_patchwam import ConfigError


@pytest.fixture
def amx(monkeypatch):
    def set_(present: bool):
        monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: present)

    return set_


def test_auto_picks_bf16_on_a_cpu_with_amx_and_fp32_without(amx):
    amx(True)
    assert precision.resolve_dtype("auto", "cpu") == ("bfloat16", "dtype=auto: this CPU has AMX")
    amx(False)
    dtype, why = precision.resolve_dtype("auto", "cpu")
    assert dtype == "float32" and "no AMX" in why
    assert precision.resolve_dtype("bfloat16", "cpu") == ("bfloat16", "set explicitly")  # as asked


def test_auto_follows_the_gpu_bf16_support(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    for supported, expected in ((True, "bfloat16"), (False, "float32")):
        monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda s=supported: s)
        assert precision.resolve_dtype("auto", "cuda")[0] == expected
    assert precision.resolve_dtype("auto", "mps")[0] == "float32"


def test_the_policy_computes_in_the_chosen_dtype_says_so_and_saves_auto(amx, tmp_path, caplog):
    amx(True)
    with caplog.at_level(logging.INFO):
        policy = tiny_policy(dtype="auto")
    assert "computes in bfloat16 (dtype=auto: this CPU has AMX)" in caplog.text
    assert policy.config.compute_dtype == torch.bfloat16
    with policy.compute_precision():
        assert torch.get_autocast_dtype("cpu") == torch.bfloat16 and torch.is_autocast_enabled("cpu")
    policy.save_pretrained(tmp_path)
    assert json.loads((tmp_path / "config.json").read_text())["dtype"] == "auto"  # chosen again on load
    amx(False)
    assert policy.config.compute_dtype == torch.float32
    with policy.compute_precision():
        assert not torch.is_autocast_enabled("cpu")


def test_a_bad_dtype_names_the_choices_auto_included():
    with pytest.raises(ConfigError, match=r"`dtype` must be one of .*'auto'\], got 'bf16'"):
        tiny_policy(dtype="bf16")
