"""A fake accelerator: CPU data behind a device that is not the CPU; run as a script, the
device checks of the training loop and of the export.

There is no GPU here, so a CUDA run's device mistakes (a CPU tensor meeting a device
tensor, ``.numpy()`` on a device tensor) are caught on torch's PrivateUse1 backend,
registered from Python as ``fakegpu``. Its tensors wrap CPU tensors and run every op with
the CPU kernels (so the results equal a CPU run's bit for bit), but, like CUDA, every op
refuses a CPU operand that is not a 0-dim scalar, and ``.numpy()`` refuses them. Tensors
reach the device as on CUDA: ``.to("fakegpu")`` and ``device="fakegpu"`` (inside
``FakeAcceleratorMode``).

The backend must be registered before autograd's engine first runs (it sizes its device
queues then) and torch allows it once per process, so the checks run in a process of their
own: ``python tests/controllers/fake_accelerator.py`` (test_training_scale.py does).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.overrides import TorchFunctionMode
from torch.utils._pytree import tree_flatten, tree_map

NAME = "fakegpu"


def fake_device() -> torch.device:
    """``fakegpu:0``, the backend registered on first use (once per process)."""
    if torch._C._get_privateuse1_backend_name() != NAME:
        from torch.utils.backend_registration import _setup_privateuseone_for_python_backend

        _setup_privateuseone_for_python_backend(NAME)
    return torch.device(NAME, 0)


def _on_device(device: object) -> bool:
    return isinstance(device, (str, torch.device)) and torch.device(device).type == NAME


class FakeDeviceTensor(torch.Tensor):
    """A CPU tensor (``inner``) that says it lives on ``fakegpu:0``."""

    inner: torch.Tensor

    @staticmethod
    def __new__(cls, inner: torch.Tensor) -> FakeDeviceTensor:
        out = torch.Tensor._make_wrapper_subclass(cls, inner.shape, strides=inner.stride(),
                                                  dtype=inner.dtype, device=fake_device(),
                                                  requires_grad=inner.requires_grad)
        out.inner = inner
        return out

    def __repr__(self) -> str:
        return f"FakeDeviceTensor({self.inner!r})"

    @classmethod
    def __torch_dispatch__(cls, func, types, args=(), kwargs=None):  # noqa: ANN001, ANN206
        kwargs = kwargs or {}
        leaves, _ = tree_flatten((args, kwargs))
        to_cpu = (func is torch.ops.aten._to_copy.default and "device" in kwargs
                  and not _on_device(kwargs["device"]))
        cpu_operands = [t for t in leaves if type(t) is torch.Tensor and t.dim() > 0]
        if cpu_operands and not to_cpu:
            raise RuntimeError(f"Expected all tensors to be on the same device, but found at "
                               f"least two devices, {fake_device()} and cpu! ({func})")

        def unwrap(t: object) -> object:
            return t.inner if isinstance(t, FakeDeviceTensor) else t

        cpu_kwargs = {k: (torch.device("cpu") if k == "device" else tree_map(unwrap, v))
                      for k, v in kwargs.items()}
        out = func(*tree_map(unwrap, args), **cpu_kwargs)
        if to_cpu:
            return out
        return tree_map(lambda t: cls(t) if type(t) is torch.Tensor else t, out)


class FakeAcceleratorMode(TorchFunctionMode):
    """Sends ``.to("fakegpu")`` and factories with ``device="fakegpu"`` to the fake device."""

    def __torch_function__(self, func, types, args=(), kwargs=None):  # noqa: ANN001, ANN206
        kwargs = kwargs or {}
        if func is torch.Tensor.to:
            src, rest = args[0], (*args[1:], *kwargs.values())
            target = next((a for a in rest if isinstance(a, (str, torch.device))), None)
            dtype = next((a for a in rest if isinstance(a, torch.dtype)), None)
            if _on_device(target) and not isinstance(src, FakeDeviceTensor):
                inner = src.detach().to(dtype) if dtype is not None else src.detach().clone()
                return FakeDeviceTensor(inner.requires_grad_(src.requires_grad))
        if _on_device(kwargs.get("device")):
            return FakeDeviceTensor(func(*args, **{**kwargs, "device": "cpu"}))
        return func(*args, **kwargs)


def check_training_matches_the_cpu() -> None:
    """The whole loop on a device that refuses CPU operands, as CUDA does: it runs and gives
    the CPU run's weights (the fake device computes with the CPU kernels)."""
    from controllers.training import neural, resolve_config
    from controllers.training.synthetic import simulate_catheter

    data = simulate_catheter(n_trials=3, n_samples=120, seed=0)
    train, val = data.split_by_trial()
    for kind, preset, extra in (("nink", "fast", {"max_updates": 6, "validations": 3}),
                                ("link", "paper", {"max_epochs": 1, "decoder_epochs": 1,
                                                   "batch_size": 64})):
        config = resolve_config(preset, horizon=5, **extra)
        on_cpu = neural.train_neural(kind, train, val, config, seed=0)
        with FakeAcceleratorMode():
            elsewhere = neural.train_neural(kind, train, val, config, seed=0,
                                            device=fake_device())
        assert all(p.device.type == "cpu" for p in elsewhere.model.net.parameters()), kind
        assert np.array_equal(on_cpu.model.A, elsewhere.model.A), kind
        assert elsewhere.history == on_cpu.history, kind
    # The check is real: a batch left on the CPU is refused.
    real_batch = neural._Windows.batch
    neural._Windows.batch = lambda self, idx=None, device=None: real_batch(self, idx)
    try:
        with FakeAcceleratorMode():
            neural.train_neural("nink", train, val, resolve_config("fast", max_updates=1,
                                                                   horizon=5),
                                seed=0, device=fake_device())
    except RuntimeError as e:
        assert "same device" in str(e), e
    else:
        raise AssertionError("a CPU batch on the fake device was not refused")
    finally:
        neural._Windows.batch = real_batch


def check_export_from_the_device() -> None:
    """numpy copies and the saved weights come from a network that is not on the CPU."""
    from controllers.models.artifact import load_model, save_model
    from controllers.training import train_model
    from controllers.training.synthetic import simulate_catheter

    data = simulate_catheter(n_trials=3, n_samples=120, seed=0)
    model, _ = train_model("nink", data, max_updates=2, validations=1, horizon=5, delays=0)
    A, z = model.A.copy(), model.lift(data.states[:5])
    with FakeAcceleratorMode():
        model.net.to(fake_device())
    assert isinstance(model.net.A, FakeDeviceTensor)
    with pytest.raises(RuntimeError):  # as on CUDA: numpy needs the CPU first
        model.net.A.detach().numpy()
    model.sync_from_net()
    assert np.array_equal(model.A, A) and np.array_equal(model.lift(data.states[:5]), z)
    with tempfile.TemporaryDirectory() as folder:
        back = load_model(save_model(model, Path(folder) / "m"))
    assert np.array_equal(back.A, A)


if __name__ == "__main__":
    fake_device()  # before autograd first runs
    check_training_matches_the_cpu()
    check_export_from_the_device()
    print(f"training and export on {fake_device()} match the CPU")
    sys.exit(0)
