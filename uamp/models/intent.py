"""The intent predictor of the paper's "Intent Representation Learning" (eqs. 2-4).

This module owns what the predictor sees and how it thinks:

* :func:`neighbor_features`, :func:`hdv_mask`, :func:`interaction_graph` and
  :func:`slot_distances_m` -- pure functions of an observation batch, read
  through the env's codec (:class:`uamp.env.features.ObservationLayout`);
  nothing else is read, so the predictor runs on what an AV really observes.
* :class:`IntentPredictor` -- one decision step of the network: a per-HDV
  ``LSTMCell`` with shared weights (eq. 2), one graph-attention layer over the
  ego-centric interaction graph (eq. 3) and an MLP decoder to the logits of the
  five primitives (eq. 4); :meth:`IntentPredictor.unroll` computes many
  consecutive decisions at once, as :class:`StateRuns` (:func:`state_runs`)
  lay out how the state flows between them.
* :class:`IntentTracker` -- the online use: it keeps each HDV's LSTM state
  across decisions, keyed by (ego agent id, vehicle id), and turns observations
  and ``infos`` into per-slot intent distributions.
* :func:`save_predictor` / :func:`load_predictor` -- checkpoints (torch
  ``state_dict`` + settings, read with ``weights_only=True``).

Nodes are the present HDV slots only: AVs follow the ego's own policy and get
no intent (paper, section 3). The graph's edges, which the paper leaves as
"spatial proximity or lane-level relevance", are ours: two HDVs are linked when
they are within ``proximity_m`` = 40 m of each other along the road and at most
``lane_reach`` = 1 lane apart (the vehicles that can interact within one 1 s
decision at highway speeds).
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from uamp.atomic import plain, read_torch_payload, write_torch_payload
from uamp.config import PREDICTOR_HIDDEN, EnvConfig, from_dict
from uamp.env.features import (EGO_COLUMN, LATERAL_FEATURES, NEIGHBOR_COLUMN, DecodedObs, ObservationLayout,
                               neighbor_blocks, without_role_gaps)
from uamp.primitives import N_PRIMITIVES
from uamp.scenarios.build import LANE_WIDTH_M

INTENT_FEATURES: tuple[str, ...] = ("dx", "dlane", "dspeed", "daccel", "lane", "speed", "accel")
"""Per-HDV input u_t^v of eq. 2: the observation's relative block, plus the
vehicle's own speed (ego speed + dspeed, / v_lim) and own acceleration (ego
accel + daccel, / 3 m/s^2) -- both already in the observation's units; with lateral
observations (``EnvConfig.lateral_obs``) also its :data:`LATERAL_INTENT_FEATURES`."""
LATERAL_INTENT_FEATURES: tuple[str, ...] = LATERAL_FEATURES
"""lateral offset in the lane, lateral speed and blinker, as the observation holds them"""
FEATURE_DIM = len(INTENT_FEATURES)
N_INTENTS = N_PRIMITIVES
"""the decoder's outputs: one logit per primitive"""
HIDDEN = PREDICTOR_HIDDEN
"""width of the LSTM state and the attention, unless a config says otherwise (set in :mod:`uamp.config`)"""
PROXIMITY_M = 40.0
"""longitudinal distance within which two HDVs are linked in the interaction graph [m]"""
LANE_REACH = 1
"""largest lane difference of two linked HDVs [lanes]"""


# -- observation -> graph inputs (pure) ------------------------------------------
def feature_dim(lateral: bool) -> int:
    """Width of u_t^v: 7, or 10 with the lateral features."""
    return FEATURE_DIM + (len(LATERAL_INTENT_FEATURES) if lateral else 0)


def _blocks(obs: np.ndarray, max_neighbors: int | None = None, lateral: bool = False) -> np.ndarray:
    """The neighbour blocks ``[N, K, block width]`` of a float32 observation batch ``[N, D]``."""
    if obs.ndim != 2:
        raise ValueError(f"observations must be [N, D], got shape {obs.shape}")
    nb = neighbor_blocks(obs, max_neighbors, lateral=lateral)
    if nb.shape[1] < 1:
        raise ValueError(f"obs has shape {obs.shape}: expected at least one neighbour slot")
    return nb


def _decode(obs: np.ndarray, *, radius_m: float = 1.0, lanes: int = 1, lateral: bool = False) -> DecodedObs:
    """A float32 observation batch ``[N, D]`` decoded by the env's codec. No function
    here reads a speed, so speeds stay in units of the limit (speed_limit_mps = 1);
    ``hdv_mask`` reads no scale at all."""
    obs = np.asarray(obs, dtype=np.float32)
    k = _blocks(obs, lateral=lateral).shape[1]
    return ObservationLayout(k, lanes, speed_limit_mps=1.0, radius_m=radius_m, lateral=lateral).decode(obs)


def neighbor_features(obs: np.ndarray, max_neighbors: int, lateral: bool = False) -> np.ndarray:
    """Per neighbour slot the :data:`INTENT_FEATURES` (then, with ``lateral``, the
    :data:`LATERAL_INTENT_FEATURES`) ``[N, K, F]``, float32; zeros for padding. In the
    observation's own (scaled) units: these are the network's inputs."""
    obs = np.asarray(obs, dtype=np.float32)
    nb = _blocks(obs, max_neighbors, lateral)
    present = nb[..., NEIGHBOR_COLUMN["present"]:NEIGHBOR_COLUMN["present"] + 1]
    own_speed = obs[:, None, EGO_COLUMN["speed"]] + nb[..., NEIGHBOR_COLUMN["dspeed"]]
    own_accel = obs[:, None, EGO_COLUMN["accel"]] + nb[..., NEIGHBOR_COLUMN["daccel"]]
    parts = [nb[..., [NEIGHBOR_COLUMN[n] for n in INTENT_FEATURES[:5]]], own_speed[..., None], own_accel[..., None]]
    if lateral:
        parts.append(nb[..., [NEIGHBOR_COLUMN[n] for n in LATERAL_INTENT_FEATURES]])
    out = np.concatenate(parts, axis=-1)
    return (out * present).astype(np.float32)


def hdv_mask(obs: np.ndarray, lateral: bool = False) -> np.ndarray:
    """``[N, K]`` bool: slots holding a present HDV (the graph's nodes)."""
    return _decode(obs, lateral=lateral).hdv


def interaction_graph(obs: np.ndarray, *, radius_m: float, lanes: int, proximity_m: float = PROXIMITY_M,
                      lane_reach: int = LANE_REACH, lateral: bool = False) -> np.ndarray:
    """Ego-centric interaction graph ``[N, K, K]`` bool (symmetric, no self loops):
    ``v``--``u`` when both are present HDVs, ``|dx_v - dx_u| <= proximity_m`` and
    their lanes differ by at most ``lane_reach``.

    ``radius_m`` and ``lanes`` undo the observation's scaling (dx / R, lane / (lanes-1)).
    """
    return _graph(_decode(obs, radius_m=radius_m, lanes=lanes, lateral=lateral), proximity_m, lane_reach)


def _graph(seen: DecodedObs, proximity_m: float, lane_reach: int) -> np.ndarray:
    """:func:`interaction_graph` of decoded observations."""
    node, x_m, lane = seen.hdv, seen.dx_m, seen.lane
    near = np.abs(x_m[:, :, None] - x_m[:, None, :]) <= proximity_m + 1e-6  # float32 obs: 40 m stays 40 m
    relevant = np.abs(lane[:, :, None] - lane[:, None, :]) <= lane_reach
    k = node.shape[1]
    return near & relevant & node[:, :, None] & node[:, None, :] & ~np.eye(k, dtype=bool)[None]


def slot_distances_m(obs: np.ndarray, *, radius_m: float, lanes: int, lateral: bool = False) -> np.ndarray:
    """Euclidean ego-to-slot distance ``[N, K]`` [m] float32 (lateral = lane difference x
    lane width); inf for padding. The input of the proximity weights of ε."""
    seen = _decode(obs, radius_m=radius_m, lanes=lanes, lateral=lateral)
    # The lateral offset is taken in float32 (the lane difference times a float32 3.2 m),
    # where seen.distance_m, the env's own distance, takes it in float64: the two can
    # differ by one float32 step. Kept so that ε stays as it has always been computed.
    lateral_m = seen.dlane.astype(np.float32) * np.float32(LANE_WIDTH_M)
    return np.where(seen.present, np.hypot(seen.dx_m, lateral_m), np.inf).astype(np.float32)


# -- the network (eqs. 2-4) ----------------------------------------------------------
class GraphAttention(nn.Module):
    """Eq. 3: ``h̄_v = tanh(W1 h_v + sum_u alpha_vu W2 h_u)`` with GAT attention
    ``alpha_vu = softmax_u LeakyReLU(a1 . W1 h_v + a2 . W2 h_u)`` over the graph
    neighbours ``u`` of ``v`` (Velickovic et al. 2018); a node without neighbours
    keeps ``tanh(W1 h_v)``."""

    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.w_self = nn.Linear(hidden, hidden)
        self.w_nbr = nn.Linear(hidden, hidden, bias=False)
        self.att_self = nn.Linear(hidden, 1, bias=False)
        self.att_nbr = nn.Linear(hidden, 1, bias=False)

    def forward(self, h: Tensor, adjacency: Tensor) -> tuple[Tensor, Tensor]:
        """``h [B, K, H]``, ``adjacency [B, K, K]`` bool -> (``h̄ [B, K, H]``, ``alpha [B, K, K]``)."""
        s = self.w_self(h)
        m = self.w_nbr(h)
        score = nn.functional.leaky_relu(self.att_self(s) + self.att_nbr(m).transpose(1, 2), 0.2)  # [B, v, u]
        # -1e9 rather than -inf: a row with no edge would be 0/0; it is zeroed below instead.
        alpha = torch.softmax(score.masked_fill(~adjacency, -1e9), dim=-1) * adjacency
        return torch.tanh(s + alpha @ m), alpha


class IntentPredictor(nn.Module):
    """Eqs. 2-4 on one decision step for ``B`` egos with ``K`` neighbour slots each.

    The recurrent state ``hc`` is ``[h, c]`` concatenated, ``[B, K, 2H]``; slots
    outside ``hdv_mask`` get a zero state and zero logits.
    """

    def __init__(self, feature_dim: int = FEATURE_DIM, hidden: int = HIDDEN, n_intents: int = N_INTENTS) -> None:
        super().__init__()
        self.feature_dim = feature_dim
        self.hidden = hidden
        self.n_intents = n_intents
        self.cell = nn.LSTMCell(feature_dim, hidden)  # eq. 2, F_psi, one set of weights for every HDV
        self.graph = GraphAttention(hidden)  # eq. 3
        self.decoder = nn.Sequential(nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, n_intents))  # eq. 4

    def initial_state(self, batch: int, slots: int) -> Tensor:
        return torch.zeros(batch, slots, 2 * self.hidden)

    def forward(self, features: Tensor, hc: Tensor, hdv_mask: Tensor, adjacency: Tensor) -> tuple[Tensor, Tensor]:
        """``features [B, K, F]``, ``hc [B, K, 2H]``, ``hdv_mask [B, K]`` bool,
        ``adjacency [B, K, K]`` bool -> (``logits [B, K, A]``, new ``hc [B, K, 2H]``)."""
        b, k, f = features.shape
        hdim = self.hidden
        h, c = hc[..., :hdim], hc[..., hdim:]
        h, c = self.cell(features.reshape(b * k, f), (h.reshape(b * k, hdim), c.reshape(b * k, hdim)))
        keep = hdv_mask.unsqueeze(-1).to(h.dtype)
        h = h.view(b, k, hdim) * keep
        c = c.view(b, k, hdim) * keep
        eye = torch.eye(k, dtype=torch.bool, device=features.device)
        edges = adjacency & hdv_mask.unsqueeze(2) & hdv_mask.unsqueeze(1) & ~eye
        h_bar, _ = self.graph(h, edges)
        logits = self.decoder(h_bar) * keep
        return logits, torch.cat([h, c], dim=-1)

    def unroll(self, features: Tensor, hc: Tensor, hdv_mask: Tensor, adjacency: Tensor,
               runs: StateRuns) -> tuple[Tensor, Tensor]:
        """``T`` consecutive decisions of ``B`` egos at once: what :meth:`forward` computes at each
        step ``t`` when the state it is given is the previous step's, carried from slot to slot as
        ``runs`` say (:func:`state_runs`).

        ``features [T, B, K, F]``, ``hc [B, K, 2H]`` the states at step -1 (zero outside the HDV
        slots; ``runs`` say which step-0 slot carries which on), ``hdv_mask [T, B, K]`` bool,
        ``adjacency [T, B, K, K]`` bool -> (``logits [T, B, K, A]``, ``hc [B, K, 2H]`` at step T - 1).

        The graph attention and the decoder read the LSTM's output but never feed back into its
        state, so the LSTM steps every run in one fused call (the runs as the sequences of a packed
        batch, each from its own initial state) and attention and decoder then see all ``T B``
        decisions as one batch: no Python loop over decisions.
        """
        t, b, k, f = features.shape
        hdim = self.hidden
        n_cells = t * b * k
        cells = torch.from_numpy(runs.cells)
        logits = features.new_zeros(n_cells, self.n_intents)
        end = features.new_zeros(b * k, 2 * hdim)
        if not len(runs.lengths):  # no HDV anywhere: zero logits, zero states
            return logits.view(t, b, k, self.n_intents), end.view(b, k, 2 * hdim)
        run, position = torch.from_numpy(runs.run), torch.from_numpy(runs.position)
        carried = torch.from_numpy(runs.carried_from)
        start = hc.reshape(b * k, 2 * hdim)[carried.clamp(min=0)] * (carried >= 0).unsqueeze(-1).to(hc.dtype)
        x = features.new_zeros(int(runs.lengths.max()), len(runs.lengths), f)  # [longest run, R, F]
        x[position, run] = features.reshape(n_cells, f)[cells]
        packed = pack_padded_sequence(x, torch.from_numpy(runs.lengths), enforce_sorted=False)
        out, (h_last, c_last) = torch.func.functional_call(
            _lstm_shell(f, hdim), {"weight_ih_l0": self.cell.weight_ih, "weight_hh_l0": self.cell.weight_hh,
                                   "bias_ih_l0": self.cell.bias_ih, "bias_hh_l0": self.cell.bias_hh},
            (packed, (start[:, :hdim].unsqueeze(0).contiguous(), start[:, hdim:].unsqueeze(0).contiguous())))
        out, _ = pad_packed_sequence(out, total_length=x.shape[0])  # [longest run, R, H]
        # Attention over the decisions that hold an HDV only, decoder on the HDV slots only: elsewhere
        # the states and logits are zero (as forward's masks make them), whatever the weights.
        decision, slot = runs.cells // k, runs.cells % k
        rows, row_of = np.unique(decision, return_inverse=True)
        row_of, slot_t = torch.from_numpy(row_of.reshape(-1)), torch.from_numpy(slot)
        h = features.new_zeros(len(rows), k, hdim).index_put((row_of, slot_t), out[position, run])
        rows_t = torch.from_numpy(rows)
        mask = hdv_mask.reshape(t * b, k)[rows_t]
        eye = torch.eye(k, dtype=torch.bool, device=features.device)
        edges = adjacency.reshape(t * b, k, k)[rows_t] & mask.unsqueeze(2) & mask.unsqueeze(1) & ~eye
        h_bar, _ = self.graph(h, edges)
        logits = logits.index_copy(0, cells, self.decoder(h_bar[row_of, slot_t]))
        # The state each slot holds after the last decision: its run's final (h, c), zero without an HDV.
        last = torch.from_numpy(runs.last)
        held = last >= 0
        if bool(held.any()):
            end = end.index_copy(0, torch.nonzero(held)[:, 0],
                                 torch.cat([h_last[0][last[held]], c_last[0][last[held]]], dim=-1))
        return logits.view(t, b, k, self.n_intents), end.view(b, k, 2 * hdim)


@functools.lru_cache(maxsize=None)
def _lstm_shell(feature_dim: int, hidden: int) -> nn.LSTM:
    """An ``nn.LSTM`` whose own weights are never used: :meth:`IntentPredictor.unroll` calls it
    with the predictor's ``LSTMCell`` parameters (``torch.func.functional_call``), the same gate
    layout (i | f | g | o), so the fused LSTM is the cell's, and the predictor's parameters, its
    ``state_dict`` and the files saved with it stay as they are. Built under a forked RNG: its
    (unused) initialisation must not move torch's global random stream, which the rest of a run
    may draw from."""
    with torch.random.fork_rng(devices=[]):
        return nn.LSTM(feature_dim, hidden)


@dataclass(frozen=True)
class StateRuns:
    """The HDV slots of ``T`` consecutive decisions of ``B`` egos (the *cells* ``(t, b, k)``) as
    *runs*: the decisions over which one vehicle's LSTM state is carried on from slot to slot.

    A run starts from a zero state (a vehicle new in the ego's slots) or from a state carried in
    from step -1, and each of its cells steps the LSTM once on the state of the one before. No
    state passes from one run to another. Arrays of indices; :func:`state_runs` builds them.
    """

    cells: np.ndarray
    """[C] int64 flat index ``(t B + b) K + k`` of each HDV cell, ascending"""
    run: np.ndarray
    """[C] int64 the run of each cell"""
    position: np.ndarray
    """[C] int64 its place in its run (0 = the run's first decision)"""
    lengths: np.ndarray
    """[R] int64 decisions in each run (>= 1)"""
    carried_from: np.ndarray
    """[R] int64 the slot ``b K + k`` at step -1 whose state the run starts from, -1 = a zero state"""
    last: np.ndarray
    """[B K] int64 the run in each slot at the last step ``T - 1``, -1 = no HDV there"""


def state_runs(prev_slot: np.ndarray, hdv_mask: np.ndarray) -> StateRuns:
    """How the LSTM state flows over ``T`` decisions of ``B`` egos, the rule :class:`IntentTracker`
    applies online: the state of HDV slot ``(t, b, k)`` steps on the state that slot
    ``prev_slot[t, b, k]`` held at step ``t - 1`` (zero where that is -1 or holds no HDV, since
    states outside the HDV slots are zero), at ``t = 0`` on the state carried in from step -1.

    ``prev_slot [T, B, K]`` int, ``hdv_mask [T, B, K]`` bool. Vectorised: the first cell of each
    run is found by pointer jumping (``log2`` of the longest run in numpy passes), never by
    stepping through the decisions. A state carried into two slots at once (a vehicle in two
    slots) cannot be a run, and raises ``ValueError``.
    """
    mask = np.asarray(hdv_mask, dtype=bool)
    prev = np.asarray(prev_slot, dtype=np.int64)
    if mask.ndim != 3 or prev.shape != mask.shape:
        raise ValueError(f"prev_slot {prev.shape} and hdv_mask {mask.shape} must both be [T, B, K]")
    t_n, b_n, k_n = mask.shape
    per_step = b_n * k_n
    cells = np.flatnonzero(mask.reshape(-1))
    n = len(cells)
    step = cells // per_step
    slot = cells % per_step  # b K + k
    from_slot = prev.reshape(-1)[cells]
    if n and from_slot.max() >= k_n:
        raise ValueError(f"prev_slot holds slot {from_slot.max()} of {k_n}")
    compact = np.full(t_n * per_step, -1, dtype=np.int64)
    compact[cells] = np.arange(n)
    linked = (step > 0) & (from_slot >= 0)
    parent = np.full(n, -1, dtype=np.int64)  # the cell whose state this one steps on; -1 = a run starts here
    parent[linked] = compact[(step[linked] - 1) * per_step + slot[linked] - slot[linked] % k_n + from_slot[linked]]
    if n and (np.bincount(parent[parent >= 0], minlength=n) > 1).any():
        raise ValueError("prev_slot carries one state into two slots of the same decision: a vehicle in two slots")
    first = np.where(parent >= 0, parent, np.arange(n))
    while True:  # pointer jumping: after j passes each cell points 2^j cells back along its run
        further = first[first]
        if np.array_equal(further, first):
            break
        first = further
    starts = parent < 0
    run_of_start = np.cumsum(starts) - 1
    run = run_of_start[first]
    position = step - step[first]
    start_cells = np.flatnonzero(starts)
    carried = (step[start_cells] == 0) & (from_slot[start_cells] >= 0)
    carried_from = np.where(carried, slot[start_cells] - slot[start_cells] % k_n + from_slot[start_cells], -1)
    last = np.full(per_step, -1, dtype=np.int64)
    at_end = step == t_n - 1
    last[slot[at_end]] = run[at_end]
    return StateRuns(cells=cells.astype(np.int64), run=run.astype(np.int64), position=position.astype(np.int64),
                     lengths=np.bincount(run, minlength=len(start_cells)).astype(np.int64),
                     carried_from=carried_from.astype(np.int64), last=last)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # no overflow for large |x|


class NumpyIntentPredictor:
    """A frozen float32 numpy copy of an :class:`IntentPredictor`: one decision step, as its
    ``forward`` computes it, then :func:`intent_probs`.

    The tracker predicts a few egos' slots once per decision, where torch's per-call overhead
    costs more than the arithmetic (about 5 ms of a 3-lane decision in torch). This copy agrees
    with the module to float32 rounding (tests/models/test_intent.py). It holds copies: take a
    new one after the weights change (:meth:`IntentTracker.reset` does).
    """

    def __init__(self, predictor: IntentPredictor) -> None:
        def t(x: Tensor) -> np.ndarray:
            return x.detach().numpy().astype(np.float32).T.copy()

        def v(x: Tensor) -> np.ndarray:
            return x.detach().numpy().astype(np.float32).copy()

        cell, graph, dec = predictor.cell, predictor.graph, predictor.decoder
        self.hidden = predictor.hidden
        self.w_ih, self.w_hh = t(cell.weight_ih), t(cell.weight_hh)  # [F, 4H], [H, 4H], gates i | f | g | o
        self.b = v(cell.bias_ih) + v(cell.bias_hh)
        self.w_self, self.b_self, self.w_nbr = t(graph.w_self.weight), v(graph.w_self.bias), t(graph.w_nbr.weight)
        self.att_self, self.att_nbr = t(graph.att_self.weight)[:, 0], t(graph.att_nbr.weight)[:, 0]  # [H]
        self.w_d1, self.b_d1, self.w_d2, self.b_d2 = t(dec[0].weight), v(dec[0].bias), t(dec[2].weight), v(dec[2].bias)

    def initial_state(self, batch: int, slots: int) -> np.ndarray:
        return np.zeros((batch, slots, 2 * self.hidden), dtype=np.float32)

    def step(self, features: np.ndarray, hc: np.ndarray, hdv_mask: np.ndarray,
             adjacency: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``features [B, K, F]``, ``hc [B, K, 2H]``, ``hdv_mask [B, K]`` bool, ``adjacency [B, K, K]``
        bool -> (intent distributions ``[B, K, A]``, zero outside the mask; new ``hc [B, K, 2H]``)."""
        n = self.hidden
        h, c = hc[..., :n], hc[..., n:]
        gates = features @ self.w_ih + h @ self.w_hh + self.b  # eq. 2, LSTM cell
        i, f = _sigmoid(gates[..., :n]), _sigmoid(gates[..., n:2 * n])
        g, o = np.tanh(gates[..., 2 * n:3 * n]), _sigmoid(gates[..., 3 * n:])
        keep = hdv_mask[..., None].astype(np.float32)
        c = (f * c + i * g) * keep
        h = o * np.tanh(c) * keep
        k = features.shape[1]
        edges = adjacency & hdv_mask[:, :, None] & hdv_mask[:, None, :] & ~np.eye(k, dtype=bool)[None]
        s = h @ self.w_self + self.b_self  # eq. 3, graph attention
        m = h @ self.w_nbr
        score = (s @ self.att_self)[:, :, None] + (m @ self.att_nbr)[:, None, :]
        score = np.where(score > 0, score, np.float32(0.2) * score)
        score = np.where(edges, score, np.float32(-1e9))
        e = np.exp(score - score.max(axis=-1, keepdims=True))
        alpha = e / e.sum(axis=-1, keepdims=True) * edges
        h_bar = np.tanh(s + alpha @ m)
        logits = (np.tanh(h_bar @ self.w_d1 + self.b_d1) @ self.w_d2 + self.b_d2) * keep  # eq. 4
        z = np.exp(logits - logits.max(axis=-1, keepdims=True))
        probs = z / z.sum(axis=-1, keepdims=True) * keep
        return probs.astype(np.float32), np.concatenate([h, c], axis=-1).astype(np.float32)


def intent_probs(logits: Tensor, hdv_mask: Tensor) -> Tensor:
    """Softmax over the primitives, zero on slots outside ``hdv_mask`` ``[..., K, A]``."""
    return torch.softmax(logits, dim=-1) * hdv_mask.unsqueeze(-1).to(logits.dtype)


@dataclass(frozen=True)
class PredictorConfig:
    """Everything needed to rebuild a predictor and the inputs it was trained on."""

    feature_dim: int = FEATURE_DIM
    """width of u_t^v (eq. 2)"""
    hidden: int = HIDDEN
    """LSTM and attention width H"""
    n_intents: int = N_INTENTS
    """number of primitives (decoder outputs)"""
    max_neighbors: int = 8
    """neighbour slots K of the observation"""
    radius_m: float = 100.0
    """perception radius R of the observation's dx / R [m]"""
    lanes: int = 3
    """lane count of the observation's lane / (lanes-1)"""
    proximity_m: float = PROXIMITY_M
    """graph edge: longitudinal distance [m]"""
    lane_reach: int = LANE_REACH
    """graph edge: lane difference [lanes]"""
    lateral: bool = False
    """the observation's blocks carry the lateral features, and u_t^v them too (``EnvConfig.lateral_obs``)"""

    @classmethod
    def for_env(cls, env_config: EnvConfig, hidden: int = HIDDEN) -> "PredictorConfig":
        return cls(feature_dim=feature_dim(env_config.lateral_obs), hidden=hidden,
                   max_neighbors=env_config.max_neighbors, radius_m=env_config.perception_radius_m,
                   lanes=env_config.scenario.lanes, lateral=env_config.lateral_obs)

    def blocks_part(self, obs: np.ndarray) -> np.ndarray:
        """The ego and neighbour blocks of observations ``[N, D]``, the predictor's whole input: without
        the role gap features (``EnvConfig.role_gap_features``), which it does not read, so that a
        predictor serves observations with and without them."""
        return without_role_gaps(obs, self.max_neighbors, self.lateral)

    def build(self) -> IntentPredictor:
        return IntentPredictor(self.feature_dim, self.hidden, self.n_intents)

    def graph_inputs(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(features [N, K, F], hdv mask [N, K], adjacency [N, K, K]) of an observation batch
        (with or without the role gap features it may end with: the predictor reads the blocks)."""
        obs = self.blocks_part(obs)
        # One decode for the mask and the graph (the tracker calls this at every decision): the
        # mask reads no scale, so it is hdv_mask's.
        seen = _decode(obs, radius_m=self.radius_m, lanes=self.lanes, lateral=self.lateral)
        return (neighbor_features(obs, self.max_neighbors, self.lateral), seen.hdv,
                _graph(seen, self.proximity_m, self.lane_reach))


# -- online tracking -------------------------------------------------------------------
class IntentTracker:
    """Per-HDV recurrent state across decisions, keyed by (ego agent id, vehicle id).

    A state is created (zeros) when an HDV enters an ego's perception (appears in
    its ``neighbor_ids``) and dropped when it leaves them, so a vehicle that
    leaves and comes back starts afresh, while a vehicle that only changes slot
    (the slots are sorted by distance) keeps its state. Call :meth:`step` once
    per decision with every active agent; the states of agents not passed are
    dropped (agents never return).

    It predicts with a numpy copy of the predictor (:class:`NumpyIntentPredictor`), taken when
    it is made and at every :meth:`reset`: reset after the predictor's weights change.
    """

    def __init__(self, predictor: IntentPredictor, config: PredictorConfig) -> None:
        self.predictor = predictor.eval()
        self.config = config
        self.net = NumpyIntentPredictor(self.predictor)
        self.states: dict[tuple[str, str], np.ndarray] = {}
        """(agent, vehicle id) -> [2H] LSTM state after the latest step"""
        self.last_inputs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        """(features, hdv mask, adjacency) of the latest step's observations"""

    def reset(self) -> None:
        """Forget every state and copy the predictor's weights afresh (call at the start of each episode)."""
        self.states = {}
        self.net = NumpyIntentPredictor(self.predictor)

    def step(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, Mapping[str, Any]],
             commit: bool = True) -> dict[str, np.ndarray]:
        """Per agent the intent distributions ``[K, A]`` float32 of its neighbour
        slots (rows of zeros for padding and AV slots). ``commit=False`` predicts
        without advancing any state (e.g. for the final observation of an AV that
        leaves, while the others carry on)."""
        agents = list(observations)
        if not agents:
            if commit:
                self.states = {}
            return {}
        obs = np.stack([np.asarray(observations[a], dtype=np.float32) for a in agents])
        feats, mask, adj = self.config.graph_inputs(obs)
        self.last_inputs = (feats, mask, adj)
        k = feats.shape[1]
        ids_of: list[tuple[str, ...]] = []
        for agent in agents:
            info = infos.get(agent)
            if info is None or "neighbor_ids" not in info:
                raise ValueError(f"infos[{agent!r}] has no 'neighbor_ids': the tracker keys states by vehicle id")
            ids = tuple(info["neighbor_ids"])
            if len(ids) != k:
                raise ValueError(f"infos[{agent!r}]['neighbor_ids'] has {len(ids)} entries for {k} slots")
            ids_of.append(ids)
        # The HDV slots, agent by agent: their states are gathered and stored as one array each.
        rows, slots = np.nonzero(mask)
        keys = [(agents[i], ids_of[i][slot]) for i, slot in zip(rows.tolist(), slots.tolist())]
        for (agent, vehicle), slot in zip(keys, slots.tolist()):
            if not vehicle:
                raise ValueError(f"{agent}: slot {slot} holds an HDV in the observation but no neighbor id")
        hc = self.net.initial_state(len(agents), k)
        known = [(j, state) for j, state in enumerate(map(self.states.get, keys)) if state is not None]
        if known:
            at = np.array([j for j, _ in known])
            hc[rows[at], slots[at]] = np.stack([state for _, state in known])
        probs, hc_new = self.net.step(feats, hc, mask, adj)
        if commit:
            self.states = dict(zip(keys, hc_new[rows, slots]))
        return {agent: probs[i] for i, agent in enumerate(agents)}


# -- checkpoints ---------------------------------------------------------------------------
PREDICTOR_FORMAT = "uamp-intent-predictor"
PREDICTOR_VERSION = 1


class PredictorError(ValueError):
    """A predictor file that cannot be used, and why."""


def save_predictor(path: Path, predictor: IntentPredictor, config: PredictorConfig,
                   extra: Mapping[str, Any] | None = None) -> Path:
    """Write ``{format, version, config, state_dict, extra}`` atomically (temporary file, then rename)."""
    payload = {"format": PREDICTOR_FORMAT, "version": PREDICTOR_VERSION, "config": asdict(config),
               "state_dict": predictor.state_dict(), "extra": plain(dict(extra or {}))}
    return write_torch_payload(path, payload)


def load_predictor(path: Path) -> tuple[IntentPredictor, PredictorConfig, dict[str, Any]]:
    """(predictor in eval mode, its config, the ``extra`` saved with it); a missing,
    corrupted or foreign file raises :class:`PredictorError` saying so."""
    payload = read_torch_payload(path, file_format=PREDICTOR_FORMAT, version=PREDICTOR_VERSION,
                                 what="intent predictor", error=PredictorError)
    try:
        config = from_dict(PredictorConfig, payload["config"])
        model = config.build()
        model.load_state_dict(payload["state_dict"])
    except (KeyError, TypeError, RuntimeError) as exc:
        raise PredictorError(f"predictor {path} does not match this uamp's network "
                             f"({type(exc).__name__}: {str(exc).splitlines()[0][:200]})") from None
    return model.eval(), config, dict(payload.get("extra", {}))
