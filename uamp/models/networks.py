"""Actor and critic networks: an MLP encoder, an optional GRU, a linear head.

One module serves feed-forward and recurrent variants so the PPO loop treats
both alike: it always runs on sequences ``[T, B, D]`` with a hidden state
``[B, H]`` (``H = 0`` when not recurrent) and episode-start flags ``[T, B]``
that reset the hidden state. Initialisation follows the PPO implementations
(orthogonal, gain sqrt(2) in hidden layers, 0.01 on the policy head, 1 on the
value head: Andrychowicz et al. 2021, "What matters in on-policy RL").
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


def _orthogonal(layer: nn.Linear, gain: float) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


class SequenceNet(nn.Module):
    """``in_dim -> MLP(hidden) -> [GRU] -> out_dim``, on sequences with resets."""

    def __init__(self, in_dim: int, out_dim: int, hidden: tuple[int, ...], recurrent: bool = False,
                 head_gain: float = 1.0) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = in_dim
        for h in hidden:
            layers += [_orthogonal(nn.Linear(width, h), math.sqrt(2.0)), nn.Tanh()]
            width = h
        self.encoder = nn.Sequential(*layers)
        self.recurrent = recurrent
        self.gru = nn.GRU(width, width) if recurrent else None
        if self.gru is not None:
            for name, param in self.gru.named_parameters():
                if "weight" in name:
                    nn.init.orthogonal_(param)
                else:
                    nn.init.zeros_(param)
        self.hidden_dim = width if recurrent else 0
        self.head = _orthogonal(nn.Linear(width, out_dim), head_gain)

    def initial_state(self, batch: int) -> Tensor:
        """Zero hidden state ``[batch, H]`` (``H = 0`` for a feed-forward net)."""
        return torch.zeros(batch, self.hidden_dim)

    def forward(self, x: Tensor, h0: Tensor, starts: Tensor) -> tuple[Tensor, Tensor]:
        """``x [T, B, D]``, ``h0 [B, H]``, ``starts [T, B]`` (1 = reset before this step)
        -> (``out [T, B, out_dim]``, ``h_T [B, H]``)."""
        z = self.encoder(x)  # [T, B, W]
        if self.gru is None:
            return self.head(z), h0
        if not bool(starts.any()):  # no reset inside the sequence: one fused GRU call
            out, h = self.gru(z, h0.unsqueeze(0))
            return self.head(out), h[0]
        h = h0
        outs = []
        for t in range(z.shape[0]):
            o, hn = self.gru(z[t:t + 1], (h * (1.0 - starts[t]).unsqueeze(-1)).unsqueeze(0))
            h = hn[0]
            outs.append(o[0])
        return self.head(torch.stack(outs)), h


def masked_logits(logits: Tensor, action_mask: Tensor) -> Tensor:
    """Logits with impossible actions (mask 0) pushed to a large negative value."""
    return logits.masked_fill(action_mask <= 0, -1e9)
