"""The minibatch loop of the models that train on one loss: BC, and SAC-Off-RM's reward model."""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
from torch import nn
from tqdm.auto import trange


def minimise(model: nn.Module, optimizer: torch.optim.Optimizer, iterations: int,
             batch_loss: Callable[[int], torch.Tensor], *, desc: str, progress: bool = True) -> np.ndarray:
    """Take `iterations` optimiser steps on `batch_loss(step)`, the model in training mode.

    Returns the loss of each step; the model is left in evaluation mode.
    """
    losses = np.empty(iterations)
    model.train()
    bar = trange(iterations, desc=desc, disable=not progress)
    for step in bar:
        loss = batch_loss(step)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses[step] = loss.item()
        if progress and step % 100 == 0:
            bar.set_postfix(loss=f"{losses[step]:.4f}")
    model.eval()
    return losses
