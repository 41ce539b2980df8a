"""planner.hf_backbone on tiny randomly initialised models of each family (tests/hf_builders.py),
saved into temporary folders: nothing is downloaded."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from silog.logformat.taxonomy import INTENTS
from silog.planner.config import ConfigError
from silog.planner.hf_backbone import (
    FAMILIES,
    HfBackboneError,
    LoadedVlm,
    add_si_tokens,
    load_vlm,
    weights_sha256,
)
from tests.hf_builders import BUILDERS, HIDDEN

FAMILY_NAMES = sorted(BUILDERS)


@pytest.fixture(autouse=True)
def _offline(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("hf_models")
    return {name: build(root / name, 0) for name, build in BUILDERS.items()}


@pytest.fixture(scope="module")
def loaded(folders: dict[str, Path]) -> dict[str, LoadedVlm]:
    models = {name: load_vlm(path) for name, path in folders.items()}
    for vlm in models.values():
        vlm.model.eval()
    return models


def test_builders_cover_every_family() -> None:
    assert set(BUILDERS) == set(FAMILIES)


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_load_reads_family_hidden_size_and_hash(
    family: str, folders: dict[str, Path], loaded: dict[str, LoadedVlm]
) -> None:
    vlm = loaded[family]
    assert vlm.family.model_type == family
    assert vlm.hidden_size == HIDDEN
    assert vlm.input_embeddings().weight.shape[1] == HIDDEN
    assert vlm.weights_sha256 == weights_sha256(folders[family])
    assert len(vlm.weights_sha256) == 64


def test_hash_follows_the_weights(tmp_path: Path, folders: dict[str, Path]) -> None:
    family = "qwen3_vl"
    same = BUILDERS[family](tmp_path / "same", 0)
    other = BUILDERS[family](tmp_path / "other", 1)
    assert weights_sha256(same) == weights_sha256(folders[family])
    assert weights_sha256(other) != weights_sha256(folders[family])
    edited = tmp_path / "edited"
    shutil.copytree(folders[family], edited)
    weights = edited / "model.safetensors"
    data = bytearray(weights.read_bytes())
    data[-1] ^= 0x01  # one bit of the last tensor
    weights.write_bytes(bytes(data))
    assert weights_sha256(edited) != weights_sha256(folders[family])


def test_unknown_family_is_a_typed_error_naming_the_supported(
    tmp_path: Path, folders: dict[str, Path]
) -> None:
    folder = tmp_path / "llava"
    shutil.copytree(folders["smolvlm"], folder)
    config = json.loads((folder / "config.json").read_text())
    config["model_type"] = "llava"
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(HfBackboneError) as raised:
        load_vlm(folder)
    assert isinstance(raised.value, ConfigError)
    message = str(raised.value)
    assert "'llava' is not supported" in message
    for name in FAMILIES:
        assert name in message


def test_missing_folder_and_missing_config_are_typed_errors(tmp_path: Path) -> None:
    with pytest.raises(HfBackboneError, match=r"no such model folder.*nothing is downloaded"):
        load_vlm(tmp_path / "absent")
    with pytest.raises(HfBackboneError, match=r"config\.json: missing"):
        load_vlm(tmp_path)


def _prefix_then_open(length: int, prefix: int) -> torch.Tensor:
    """(1, L, L): the first ``prefix`` queries read only the prefix, both ways; the rest read
    every key, later ones included (neither pattern is causal)."""
    mask = torch.ones(1, length, length, dtype=torch.bool)
    mask[:, :prefix, prefix:] = False
    return mask


@pytest.mark.parametrize("additive", [False, True], ids=["bool", "additive"])
@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_language_model_obeys_a_4d_mask(
    family: str, additive: bool, loaded: dict[str, LoadedVlm]
) -> None:
    _check_mask(loaded[family], additive)


def test_boolean_mask_under_eager_attention(folders: dict[str, Path]) -> None:
    vlm = load_vlm(folders["qwen2_5_vl"])
    vlm.model.set_attn_implementation("eager")
    assert vlm.model.config._attn_implementation == "eager"
    vlm.model.eval()
    _check_mask(vlm, additive=False)


def _check_mask(vlm: LoadedVlm, additive: bool) -> None:
    generator = torch.Generator().manual_seed(3)
    length, prefix = 6, 3
    x = torch.randn(1, length, HIDDEN, generator=generator)
    mask = _prefix_then_open(length, prefix)[:, None]  # (1, 1, L, L)
    if additive:
        mask = torch.zeros(mask.shape).masked_fill(~mask, torch.finfo(torch.float32).min)
    with torch.no_grad():
        base = vlm.run_language_model(x, mask)
        later = x.clone()
        later[:, 4] += torch.randn(HIDDEN, generator=generator)
        moved_later = vlm.run_language_model(later, mask)
        earlier = x.clone()
        earlier[:, 1] += torch.randn(HIDDEN, generator=generator)
        moved_earlier = vlm.run_language_model(earlier, mask)
    assert base.shape == (1, length, HIDDEN)
    # A key hidden from the prefix changes nothing there ...
    torch.testing.assert_close(moved_later[:, :prefix], base[:, :prefix], atol=1e-5, rtol=0)
    # ... and reaches a query before it that may read it: the mask is not made causal.
    assert (moved_later[:, 3] - base[:, 3]).abs().max() > 1e-3
    # Inside the prefix attention goes both ways.
    assert (moved_earlier[:, 0] - base[:, 0]).abs().max() > 1e-3


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_image_features_are_tokens_in_the_hidden_size(
    family: str, loaded: dict[str, LoadedVlm]
) -> None:
    vlm = loaded[family]
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, size=(2, 32, 32, 3), dtype=np.uint8)
    with torch.no_grad():
        features = vlm.image_features(images)
    assert features.embeds.shape == (2, 4, HIDDEN)  # 32 x 32, 8-pixel patches merged 2 x 2
    assert (features.embeds[0] - features.embeds[1]).abs().max() > 1e-4
    if family == "qwen3_vl":
        assert [tuple(layer.shape) for layer in features.deepstack] == [(2, 4, HIDDEN)]
    else:
        assert features.deepstack == []


def test_qwen3_vl_deepstack_reaches_only_the_image_positions(loaded: dict[str, LoadedVlm]) -> None:
    vlm = loaded["qwen3_vl"]
    images = np.random.default_rng(1).integers(0, 256, size=(1, 32, 32, 3), dtype=np.uint8)
    with torch.no_grad():
        features = vlm.image_features(images)
        x = torch.randn(1, 6, HIDDEN, generator=torch.Generator().manual_seed(5))
        x[:, 1:5] = features.embeds
        positions = torch.zeros(1, 6, dtype=torch.bool)
        positions[:, 1:5] = True
        mask = torch.ones(1, 6, 6, dtype=torch.bool)
        mask[:, 0, 1:] = False  # the first token reads only itself
        plain = vlm.run_language_model(x, mask)
        stacked = vlm.run_language_model(x, mask, deepstack=(positions, features.deepstack))
    torch.testing.assert_close(stacked[:, 0], plain[:, 0], atol=1e-5, rtol=0)
    assert (stacked[:, 1:5] - plain[:, 1:5]).abs().max() > 1e-4


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_si_tokens_are_single_tokens(family: str, folders: dict[str, Path]) -> None:
    vlm = load_vlm(folders[family])  # a fresh copy: adding tokens changes it
    spare_rows = family != "smolvlm"
    if not spare_rows:  # a table exactly the tokenizer's size has to grow
        vlm.model.resize_token_embeddings(len(vlm.tokenizer))
    rows = vlm.input_embeddings().weight.shape[0]
    added = add_si_tokens(vlm.tokenizer, vlm.model)
    assert added == len(INTENTS) + 2
    # Spare rows past the tokenizer are used, never dropped; else the table grows to fit.
    expected = rows if spare_rows else len(vlm.tokenizer)
    assert vlm.input_embeddings().weight.shape[0] == expected >= len(vlm.tokenizer)
    assert vlm.model.get_output_embeddings().weight.shape[0] == expected
    for name in INTENTS:
        ids = vlm.tokenizer.encode(name, add_special_tokens=False)
        assert vlm.tokenizer.convert_ids_to_tokens(ids) == [name]
    span = vlm.tokenizer.encode("<INTENT>lane_keeping</INTENT>", add_special_tokens=False)
    assert vlm.tokenizer.convert_ids_to_tokens(span) == ["<INTENT>", "lane_keeping", "</INTENT>"]
    assert add_si_tokens(vlm.tokenizer, vlm.model) == 0
