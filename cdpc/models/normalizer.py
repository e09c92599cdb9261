"""Per-dimension standardisation, and the checkpoint format every model of `cdpc.models` shares.

Networks learn faster on inputs and targets of unit scale, and a planner or loss must map
their outputs back to physical units. The statistics therefore live *inside* the model as
buffers: they move with `.to(device)` and are saved and loaded with the weights, so a model
read back from disk can never be used with the wrong statistics.

Each model also has an *inference form* (`inference(device)`): its weights read out once into
plain tensors with the normalisers folded in (`Normalizer.fold_into`), for the planner's
inner loop (`cdpc.imagination`). It computes what the module computes, under no_grad, in
eval semantics, without the per-call checks and conversions.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import torch
from torch import nn

from cdpc.io import CorruptFileError, load_torch, write_torch

CHECKPOINT_FORMAT = "cdpc-model-v1"


def as_tensor(x, device: torch.device) -> torch.Tensor:
    """float32 tensor on `device` from a numpy array, a list or a tensor (kept as is if it fits)."""
    if isinstance(x, torch.Tensor):
        return x.to(device=device, dtype=torch.float32)
    array = np.asarray(x, dtype=np.float32)
    if not array.flags.writeable:  # the datasets' arrays are read-only; torch wants its own copy
        array = array.copy()
    return torch.as_tensor(array, device=device)


def check_last_dim(name: str, x: torch.Tensor, dim: int, ndims: tuple[int, ...] | None = None) -> None:
    """Raise a ValueError naming `name` unless x is [..., dim] (and has one of `ndims` dims)."""
    if x.ndim == 0 or x.shape[-1] != dim or (ndims is not None and x.ndim not in ndims):
        if ndims is None:
            expected = f"[..., {dim}]"
        else:
            expected = " or ".join(f"[{', '.join(['*'] * (n - 1) + [str(dim)])}]" for n in ndims)
        raise ValueError(f"{name} must have shape {expected}, got {tuple(x.shape)}")


class Normalizer(nn.Module):
    """x ↦ (x − mean) / std per dimension, with std floored at `min_std`.

    The floor matters: a dimension that never changes in the data (e.g. the change of the
    goal position within a Reacher episode) has std 0 and would otherwise divide by zero.
    Without statistics it is the identity (mean 0, std 1).
    """

    def __init__(self, dim: int, mean=None, std=None, min_std: float = 1e-4):
        super().__init__()
        if dim < 1:
            raise ValueError(f"dim must be a positive integer, got {dim}")
        self.dim = int(dim)
        self.min_std = float(min_std)
        mean = torch.zeros(dim) if mean is None else torch.as_tensor(mean, dtype=torch.float32)
        std = torch.ones(dim) if std is None else torch.as_tensor(std, dtype=torch.float32)
        if mean.shape != (dim,) or std.shape != (dim,):
            raise ValueError(f"mean and std must have shape [{dim}], got {tuple(mean.shape)} and {tuple(std.shape)}")
        self.register_buffer("mean", mean.clone())
        self.register_buffer("std", std.clamp_min(self.min_std))

    @classmethod
    def from_data(cls, data, min_std: float = 1e-4) -> "Normalizer":
        """Statistics of `data` [..., d] over every leading dimension."""
        data = np.asarray(data, dtype=np.float64)
        if data.ndim < 1 or data.size == 0:
            raise ValueError(f"data must be a non-empty array [..., d], got shape {data.shape}")
        if not np.isfinite(data).all():
            raise ValueError("data for a Normalizer contains NaN or inf")
        flat = data.reshape(-1, data.shape[-1])
        return cls(flat.shape[1], flat.mean(axis=0), flat.std(axis=0), min_std=min_std)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        check_last_dim("x", x, self.dim)
        return (x - self.mean) / self.std

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        check_last_dim("x", x, self.dim)
        return x * self.std + self.mean

    def extra_repr(self) -> str:
        return f"dim={self.dim}, min_std={self.min_std}"

    def stats(self, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, std) as float32 tensors on `device`."""
        return self.mean.detach().to(device, torch.float32), self.std.detach().to(device, torch.float32)

    def fold_into(self, weight: torch.Tensor, bias: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A layer y = W·normalize(x) + b as y = W′x + b′ (W [out, in], nn.Linear's layout):
        the inference forms of the models normalise for free."""
        mean, std = self.stats(weight.device)
        folded = weight / std
        return folded.contiguous(), bias - folded @ mean


def inference_copy(tensor: torch.Tensor, device: torch.device, flush_subnormal: bool = True) -> torch.Tensor:
    """A float32 copy of a weight on `device` for a model's inference form.

    flush_subnormal sets subnormal floats (|w| < 1.2e-38) to 0. Why: weight decay drives the
    weights of dead ReLU units towards 0, and a trained dynamics model holds thousands of
    subnormal weights. x86 CPUs multiply those ~10x slower: measured here, a control step took
    59 ms instead of 8 ms. Zeroing them changes no prediction by more than ~1e-38 per weight.
    """
    copy = tensor.detach().to(device, torch.float32)
    if not flush_subnormal:
        return copy.clone()
    return torch.where(copy.abs() < torch.finfo(copy.dtype).tiny, torch.zeros_like(copy), copy)


class Checkpointed(nn.Module):
    """A model saved as one file: its constructor arguments plus every parameter and buffer.

    Subclasses return their constructor arguments from `config()`; buffers (normalizer
    statistics, action bounds) are restored by `load_state_dict`, so the config only needs
    what fixes the shapes.
    """

    def config(self) -> dict[str, Any]:
        raise NotImplementedError

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> "Checkpointed":
        return cls(**config)

    @property
    def device(self) -> torch.device:
        return next(self.buffers()).device

    def save(self, path: str | os.PathLike) -> None:
        """Write atomically (a reader sees the old checkpoint or the new one, never a torn one), byte-stable,
        with its SHA-256 in `<path>.sha256` (cdpc.io.write_torch)."""
        payload = {
            "format": CHECKPOINT_FORMAT,
            "class": type(self).__name__,
            "config": self.config(),
            "state_dict": {k: v.detach().cpu() for k, v in self.state_dict().items()},
        }
        write_torch(path, payload)

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | torch.device = "cpu"):
        """Read a checkpoint `save` wrote; CorruptFileError if its bytes fail their recorded SHA-256."""
        if not os.path.exists(path):
            raise FileNotFoundError(f"no {cls.__name__} checkpoint at {path}")
        try:
            payload = load_torch(path, map_location="cpu", weights_only=True)
        except CorruptFileError:
            raise
        except Exception as error:  # torch raises many kinds for an unreadable file
            raise ValueError(f"{path} is not a readable {cls.__name__} checkpoint: {error}") from error
        if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path} is not a {CHECKPOINT_FORMAT} checkpoint")
        if payload.get("class") != cls.__name__:
            raise ValueError(f"{path} holds a {payload.get('class')}, expected a {cls.__name__}")
        model = cls.from_config(payload["config"])
        model.load_state_dict(payload["state_dict"])
        return model.to(device)
