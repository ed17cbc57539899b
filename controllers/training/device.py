"""Which torch device trains the neural models: ``auto``, ``cpu`` or ``cuda``.

``auto`` takes CUDA when torch sees a CUDA device and the CPU otherwise; the pinned torch
wheel is the CPU build, so ``auto`` means the CPU unless the CUDA build is installed
(docs/models.md). The CPU is the tested path and the only one whose weights a seed fixes
bit for bit; a CUDA run is recorded as such in the model's manifest.
"""

from __future__ import annotations

from typing import Literal, get_args

from hardware.errors import ConfigError

DeviceChoice = Literal["auto", "cpu", "cuda"]
DEVICE_CHOICES: tuple[str, ...] = get_args(DeviceChoice)


def resolve_device(choice: str) -> str:
    """The torch device name to train on ("cpu" or "cuda:<index>") for a DeviceChoice."""
    import torch

    if choice not in DEVICE_CHOICES:
        raise ConfigError(f"unknown training device {choice!r}; choose one of {DEVICE_CHOICES}")
    cuda = torch.cuda.is_available()
    if choice == "cuda" and not cuda:
        raise ConfigError(f"training device 'cuda' asked for, but torch {torch.__version__} "
                          "sees no CUDA device (the pinned wheel is the CPU build; "
                          "docs/models.md says how to install the CUDA one)")
    if choice == "cpu" or not cuda:
        return "cpu"
    return f"cuda:{torch.cuda.current_device()}"
