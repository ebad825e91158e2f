"""The runtimes seam: fp32 torch and ONNX Runtime against the plain model, input checks, thread
safety, building a runtime by name and the one list of names (bf16, INT8 and ``auto``:
test_runtime_auto.py)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import threading
from typing import get_args

import numpy as np
import pydantic
import pytest

from service.config import Settings
from service.inference.loading import LoadedModel, load_runtime
from service.inference.runtimes.base import ModelRuntime, RuntimeUnavailableError
from service.inference.runtimes.build import RUNTIME_CLASSES, make_runtime
from service.inference.runtimes.choice import choose_runtime
from service.inference.runtimes.names import AUTO, RUNTIME_CHOICES, RUNTIMES, RuntimeName
from service.inference.runtimes.onnx_cpu import OnnxRuntime
from service.inference.runtimes.torch_cpu import TorchRuntime
from service.model import CheckpointError, ModelMetadata, QNetwork, untrained_model
from tests.service.qnet_helpers import SMALL, q_of, random_batch, with_running_stats

HAS_ONNXRUNTIME = importlib.util.find_spec("onnxruntime") is not None


@pytest.fixture(scope="module")
def served():
    model, metadata = untrained_model(SMALL, seed=0)
    return with_running_stats(model), metadata


@pytest.fixture(scope="module")
def torch_runtime(served):
    return TorchRuntime(*served)


@pytest.fixture(scope="module")
def onnx_runtime(served):
    if not HAS_ONNXRUNTIME:
        pytest.skip("onnxruntime is not installed (pip install onnxruntime onnx)")
    return OnnxRuntime(*served)


def test_torch_runtime_matches_the_plain_model_in_eval_mode(served, torch_runtime):
    model, _ = served
    x = random_batch(5)
    q = torch_runtime.predict(x)
    assert q.shape == (5, 5, 3) and q.dtype == np.float32
    # channels_last may pick other conv kernels: equal up to float32 summation order.
    np.testing.assert_allclose(q, q_of(model, x).numpy(), rtol=0, atol=1e-5)
    assert isinstance(torch_runtime, ModelRuntime) and torch_runtime.name == "torch"


def test_torch_runtime_leaves_the_callers_model_alone():
    model = QNetwork(SMALL).train()
    _, metadata = untrained_model(SMALL)
    TorchRuntime(model, metadata)
    assert model.training
    assert model.trunk.conv1.weight.is_contiguous()  # not switched to channels_last


@pytest.mark.parametrize("batch", [1, 12, 48])
def test_torch_and_onnx_agree(torch_runtime, onnx_runtime, batch):
    x = random_batch(batch, seed=batch)
    q_torch = torch_runtime.predict(x)
    q_onnx = onnx_runtime.predict(x)
    assert q_onnx.shape == (batch, 5, 3) and q_onnx.dtype == np.float32
    assert np.abs(q_torch).max() > 1e-2  # the comparison is not between two near-zero arrays
    assert np.abs(q_torch - q_onnx).max() < 1e-4
    assert onnx_runtime.name == "onnx"


@pytest.mark.parametrize("name", ["torch", "onnx"])
def test_runtime_input_checks_and_empty_batch(name, torch_runtime, request):
    runtime = torch_runtime if name == "torch" else request.getfixturevalue("onnx_runtime")
    assert runtime.predict(np.zeros((0, 3, 64, 64), np.float32)).shape == (0, 5, 3)
    with pytest.raises(ValueError, match=r"expected a batch of shape \(B, 3, 64, 64\)"):
        runtime.predict(np.zeros((2, 3, 96, 96), np.float32))
    with pytest.raises(ValueError, match="expected a batch"):
        runtime.predict(np.zeros((3, 64, 64), np.float32))
    x64 = random_batch(2).astype(np.float64)  # other dtypes are converted, not rejected
    np.testing.assert_allclose(
        runtime.predict(x64), runtime.predict(x64.astype(np.float32)), atol=1e-6
    )
    read_only = random_batch(2)
    read_only.setflags(write=False)
    assert runtime.predict(read_only).shape == (2, 5, 3)


def test_runtime_predict_is_safe_from_several_threads(torch_runtime):
    inputs = [random_batch(3, seed=s) for s in range(6)]
    expected = [torch_runtime.predict(x) for x in inputs]
    results: dict[int, np.ndarray] = {}

    def work(i: int) -> None:
        results[i] = torch_runtime.predict(inputs[i])

    threads = [threading.Thread(target=work, args=(i,)) for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i, q in enumerate(expected):
        np.testing.assert_array_equal(results[i], q)


def test_make_runtime(served, monkeypatch):
    model, metadata = served
    assert make_runtime("torch", model, metadata).name == "torch"
    with pytest.raises(ValueError, match="unknown model runtime 'tensorrt'; choose one of torch"):
        make_runtime("tensorrt", model, metadata)
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # makes `import onnxruntime` fail
    with pytest.raises(RuntimeUnavailableError, match=r"pip install onnxruntime onnx"):
        make_runtime("onnx", model, metadata)
    assert issubclass(RuntimeUnavailableError, ImportError)


def test_runtime_rejects_metadata_for_another_network(served):
    model, _ = served
    with pytest.raises(CheckpointError, match="input_size"):
        TorchRuntime(model, ModelMetadata(input_size=(96, 96)))


def test_one_list_of_runtime_names_feeds_the_settings_and_the_runtimes():
    assert get_args(RuntimeName) == RUNTIME_CHOICES and RUNTIME_CHOICES[0] == AUTO
    assert RUNTIMES == ("torch", "onnx", "bf16", "int8")  # most exact first
    assert tuple(RUNTIME_CLASSES) == RUNTIMES
    assert all(cls.name == name for name, cls in RUNTIME_CLASSES.items())
    for name in RUNTIME_CHOICES:
        assert Settings(runtime=name).runtime == name
    with pytest.raises(pydantic.ValidationError, match="runtime"):
        Settings(runtime="tensorrt")


def test_the_runtime_names_load_no_torch_or_pydantic():
    code = (
        "import sys\n"
        "from service.inference.runtimes.names import RUNTIME_CHOICES\n"
        "print(','.join(sorted({m.split('.')[0] for m in sys.modules})))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    loaded = set(out.stdout.strip().split(","))
    assert "service" in loaded and not loaded & {"torch", "pydantic", "numpy", "fastapi"}


def test_a_named_runtime_is_chosen_as_named_with_no_selection(served):
    choice = choose_runtime("torch", *served, threads=1)
    assert choice.name == choice.asked == "torch" and choice.selection is None
    with pytest.raises(ValueError, match="unknown model runtime 'auto'"):
        make_runtime(AUTO, *served)  # auto is a choice among runtimes, not one of them


def test_load_runtime_returns_one_object_naming_the_network_and_its_runtime():
    loaded = load_runtime(untrained=True, untrained_input_size=32, runtime="torch", threads=1)
    assert isinstance(loaded, LoadedModel) and loaded.label == "untrained"
    assert loaded.runtime.name == "torch" and loaded.selection is None
    assert loaded.metadata is loaded.runtime.metadata and loaded.metadata.input_size == (32, 32)
    # frozen: nothing is attached afterwards (the type alone is the contract: dataclasses raise
    # FrozenInstanceError, an AttributeError, with a message of their own)
    with pytest.raises(AttributeError):
        loaded.label = "other"
