"""Argument checks shared by the pure numerical modules."""

from __future__ import annotations

from torch import Tensor


def require_same_shape(**tensors: Tensor) -> None:
    """Raise if the named tensors do not all have one shape (no silent broadcasting:
    a ``[T]`` and a ``[T, 1]`` would otherwise make a ``[T, T]``), or are scalars."""
    items = list(tensors.items())
    first_name, first = items[0]
    for name, tensor in items[1:]:
        if tensor.shape != first.shape:
            raise ValueError(f"{name} has shape {tuple(tensor.shape)} but {first_name} has "
                             f"{tuple(first.shape)}: all must be [T] or [T, B] alike")
    if first.dim() == 0:
        raise ValueError(f"{first_name} is a scalar: expected [T] or [T, B] (time first)")
