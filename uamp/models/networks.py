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

import numpy as np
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


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # no overflow for large |x|, unlike 1 / (1 + exp(-x))


class NumpySequenceNet:
    """A frozen float32 numpy copy of a :class:`SequenceNet` that runs one decision of ``N`` agents.

    Acting runs one step of a few agents per call, where torch's per-call overhead
    (dispatch, autograd bookkeeping, module hooks) costs more than the arithmetic: this copy
    is much cheaper per call (``uamp bench train``: inference share 0.30 -> 0.13) and agrees with
    the module to float32 rounding
    (tests/models/test_networks.py). It holds copies, so later updates of the module do not
    reach it: take a new one after changing the weights.
    """

    def __init__(self, net: SequenceNet) -> None:
        with torch.no_grad():
            linears = [m for m in net.encoder if isinstance(m, nn.Linear)]
            self.layers = [(m.weight.numpy().T.copy(), m.bias.numpy().copy()) for m in linears]
            self.head = (net.head.weight.numpy().T.copy(), net.head.bias.numpy().copy())
            self.hidden_dim = net.hidden_dim
            if net.gru is not None:
                self.w_ih = net.gru.weight_ih_l0.numpy().T.copy()  # [W, 3H], gates r | z | n
                self.w_hh = net.gru.weight_hh_l0.numpy().T.copy()
                self.b_ih = net.gru.bias_ih_l0.numpy().copy()
                self.b_hh = net.gru.bias_hh_l0.numpy().copy()

    def initial_state(self, batch: int) -> np.ndarray:
        """Zero hidden state ``[batch, H]``."""
        return np.zeros((batch, self.hidden_dim), dtype=np.float32)

    def step(self, x: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``x [N, D]``, ``h [N, H]`` -> (``out [N, out_dim]``, new ``h [N, H]``); no reset inside."""
        z = np.asarray(x, dtype=np.float32)
        for w, b in self.layers:
            z = np.tanh(z @ w + b)
        if self.hidden_dim:
            n = self.hidden_dim
            gi = z @ self.w_ih + self.b_ih
            gh = h @ self.w_hh + self.b_hh
            r = _sigmoid(gi[:, :n] + gh[:, :n])
            u = _sigmoid(gi[:, n:2 * n] + gh[:, n:2 * n])
            cand = np.tanh(gi[:, 2 * n:] + r * gh[:, 2 * n:])
            h = (1.0 - u) * cand + u * h
            z = h
        w, b = self.head
        return z @ w + b, h
