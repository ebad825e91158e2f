"""Which model the server loads: a configured checkpoint, else the shipped default, else none."""

from __future__ import annotations

from pathlib import Path

import pytest

from service.config import Settings
from service.inference.loading import load_runtime
from service.inference.value_model import runtime_from_settings
from service.model import DEFAULT_CHECKPOINT, load_checkpoint, save_checkpoint, untrained_model
from service.model.loading import resolve_checkpoint


def test_a_configured_checkpoint_wins(tmp_path: Path) -> None:
    model, meta = untrained_model((32, 32))
    path = save_checkpoint(tmp_path / "mine.pt", model, meta)
    assert resolve_checkpoint(path) == path
    loaded = load_runtime(path, threads=1)
    assert loaded.label == str(path) and loaded.runtime.metadata.input_size == (32, 32)


def test_untrained_flag_overrides_every_checkpoint(tmp_path: Path) -> None:
    model, meta = untrained_model((32, 32))
    path = save_checkpoint(tmp_path / "mine.pt", model, meta)
    settings = Settings(checkpoint=path, untrained=True, untrained_input_size=48, torch_threads=1)
    loaded = runtime_from_settings(settings)
    assert loaded.label == "untrained"
    assert loaded.metadata.trained is False and loaded.metadata.input_size == (48, 48)


@pytest.mark.skipif(not DEFAULT_CHECKPOINT.is_file(), reason="no default model installed")
def test_the_shipped_default_is_a_small_trained_checkpoint() -> None:
    assert resolve_checkpoint(None) == DEFAULT_CHECKPOINT
    assert DEFAULT_CHECKPOINT.stat().st_size <= 25 * 1024 * 1024  # issue 5: at most 25 MB
    _, meta = load_checkpoint(DEFAULT_CHECKPOINT)
    assert meta.trained is True
    for key in ("supervision", "steps", "wall_s", "command", "q_config", "trunk"):
        assert key in meta.training, key
    card = DEFAULT_CHECKPOINT.with_name("MODEL_CARD.md")
    assert card.is_file() and "sim_runner train" in card.read_text()
