"""Initialising a model's conv2 and conv3 from torchvision AlexNet weights on disk (the
``paper`` preset's layout; nothing is downloaded)."""

from __future__ import annotations

import os

import torch
from torch import nn

__all__ = ["ALEXNET_KEYS", "load_alexnet"]

# torchvision's AlexNet: features.3 is conv2 (192x64x5x5), features.6 is conv3 (384x192x3x3).
ALEXNET_KEYS = {1: "features.3", 2: "features.6"}


def load_alexnet(model: nn.Module, path: str | os.PathLike) -> list[str]:
    """Initialise conv2 and conv3 from a torchvision-format AlexNet state dict on disk.

    Nothing is downloaded: ``path`` is a file saved with ``torch.save(alexnet.state_dict())``.
    Raises ``ValueError`` if the file lacks the layers or their shapes do not match the model's
    (the model must use AlexNet's conv2/conv3 shapes, as the ``paper`` preset does).
    Returns the names of the layers loaded.
    """
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch.load raises many kinds on a bad file
        raise ValueError(f"cannot read AlexNet weights from {path}: {exc}") from None
    if not isinstance(state, dict):
        raise ValueError(f"{path} is not a state dict")
    convs = model.backbone.convs
    loaded = []
    for index, prefix in ALEXNET_KEYS.items():
        if index >= len(convs):
            raise ValueError("the model has no conv2/conv3 to initialise")
        conv = convs[index]
        for part in ("weight", "bias"):
            key = f"{prefix}.{part}"
            if key not in state:
                raise ValueError(f"{path} has no {key!r}: not a torchvision AlexNet state dict")
            src, dst = state[key], getattr(conv, part)
            if tuple(src.shape) != tuple(dst.shape):
                raise ValueError(f"AlexNet {key} has shape {tuple(src.shape)} but conv{index + 1} "
                                 f"of this model has {tuple(dst.shape)}; use the paper preset")
            with torch.no_grad():
                dst.copy_(src)
        loaded.append(f"conv{index + 1}")
    return loaded
