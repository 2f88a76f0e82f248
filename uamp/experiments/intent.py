"""Intent predictor experiments: record labelled data from env episodes, train by
truncated BPTT, measure accuracy and calibration (``uamp intent record|train|eval``).

Dataset (one ``.npz``, written atomically, read with ``allow_pickle=False``): the
rows of :mod:`uamp.models.intent_rows` (one per episode, ego AV and decision step;
its docstring has the layout), one array per column, plus ``meta_json`` (format,
version, env config, seeds, policy, versions). Rows are recorded by
:class:`~uamp.models.intent_rows.IntentRowRecorder`, the recorder RL rollouts use too.

Training carries each HDV's LSTM state along an ego's sequence by track id with
exactly the rule of :class:`~uamp.models.intent.IntentTracker` (new when the
vehicle enters the ego's slots, dropped when it leaves them), so a trained
predictor behaves online as it did in training.

Metrics are pure numpy functions of ``probs [M, A]`` and ``labels [M]``:
accuracy, negative log-likelihood (nats), multi-class Brier score (sum over
classes, in [0, 2]), expected calibration error over 10 equal-width bins of the
top-label confidence (bin b holds confidences in [b/10, (b+1)/10), the last bin
includes 1), and the normalised entropy H / ln|A| in [0, 1] that docs/design.md
section 4 uses as the scale of ε. With lateral features, :func:`lane_change_by_lead` also
asks whether a lane change was foreseen or only seen under way: recall and precision at lead
times before the manoeuvre's lateral motion shows, from each ego's track of each HDV.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np
import torch

from uamp import metrics
from uamp.algos.rule_based import RULE_BASED
from uamp.atomic import atomic_path
from uamp.config import EnvConfig, build_env_config, from_dict, to_dict
from uamp.primitives import ACTIONS, N_PRIMITIVES, Primitive
from uamp.uncertainty import DEFAULT_ALPHA_PER_M, epsilon
from uamp.env import HighwayEnv
from uamp.env.features import LATERAL_SPEED_SCALE_MPS
from uamp.models.intent import (FEATURE_DIM, INTENT_FEATURES, LATERAL_INTENT_FEATURES, IntentPredictor,
                                PredictorConfig, feature_dim, intent_probs, state_runs)
# The row layout and its container live with the recorder; they stay importable from here.
from uamp.experiments.settings import IntentDataError, IntentTrainConfig, RECORD_POLICY  # noqa: F401  (re-exported)
from uamp.models.intent_rows import (ARRAYS, DATA_FORMAT, DATA_VERSION, STYLE_CODE, IntentDataset,
                                     IntentRowRecorder)
from uamp.provenance import versions



# == dataset files ====================================================================
def save_dataset(dataset: IntentDataset, path: Path) -> Path:
    """Write ``dataset`` as a compressed npz atomically (temporary file, then rename)."""
    arrays = {name: np.asarray(a, dtype=ARRAYS[name][0]) for name, a in dataset.arrays().items()}
    arrays["meta_json"] = np.array(json.dumps(dataset.meta, sort_keys=True))
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:  # a file object: np.savez adds no suffix
        np.savez_compressed(fh, **arrays)
    return Path(path)


def load_dataset(path: Path) -> IntentDataset:
    """Read and check a dataset file; anything wrong raises :class:`IntentDataError` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise IntentDataError(f"dataset {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as npz:
            stored = {name: npz[name] for name in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        first = str(exc).splitlines()[0][:200] if str(exc) else ""
        raise IntentDataError(f"cannot read dataset {path}: it is corrupted or not an npz file "
                              f"({type(exc).__name__}: {first})") from None
    missing = [name for name in (*ARRAYS, "meta_json") if name not in stored]
    if missing:
        raise IntentDataError(f"{path} is not a uamp intent dataset: no {', '.join(missing)}")
    try:
        meta = json.loads(str(stored.pop("meta_json")))
    except json.JSONDecodeError:
        raise IntentDataError(f"dataset {path} has unreadable metadata (meta_json)") from None
    if not isinstance(meta, dict) or meta.get("format") != DATA_FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise IntentDataError(f"{path} is not a uamp intent dataset (format {found!r}, expected {DATA_FORMAT!r})")
    if meta.get("version") != DATA_VERSION:
        raise IntentDataError(f"dataset {path} has format version {meta.get('version')}, "
                              f"this uamp reads {DATA_VERSION}")
    n = len(stored["episode"])
    k = stored["hdv_mask"].shape[1] if stored["hdv_mask"].ndim == 2 else -1
    for name, (dtype, ndim) in ARRAYS.items():
        a = stored[name]
        if a.dtype != dtype or a.ndim != ndim or len(a) != n or (ndim >= 2 and a.shape[1] != k) \
                or (name == "adjacency" and a.shape[2] != k):
            raise IntentDataError(f"dataset {path}: array {name} has dtype {a.dtype} and shape {a.shape}, "
                                  f"expected {np.dtype(dtype)} with {ndim} dims, {n} rows and {k} slots")
    if stored["features"].shape[2] not in (feature_dim(False), feature_dim(True)):
        raise IntentDataError(f"dataset {path} has {stored['features'].shape[2]} features per slot, this uamp uses "
                              f"{feature_dim(False)} ({', '.join(INTENT_FEATURES)}) or, with lateral observations, "
                              f"{feature_dim(True)} (also {', '.join(LATERAL_INTENT_FEATURES)})")
    labels = stored["labels"]
    if labels.size and (labels.min() < -1 or labels.max() >= N_PRIMITIVES):
        raise IntentDataError(f"dataset {path}: labels outside -1..{N_PRIMITIVES - 1}")
    for a in stored.values():
        a.setflags(write=False)
    return IntentDataset(**stored, meta=meta)


def concat_datasets(datasets: Sequence[IntentDataset]) -> IntentDataset:
    """One dataset of several recordings; episode indices are renumbered so they stay distinct."""
    if not datasets:
        raise IntentDataError("no dataset given")
    geometry = {_geometry(d.meta) for d in datasets}
    if len(geometry) > 1:
        raise IntentDataError(f"datasets of different perception (radius_m, lanes, max_neighbors, lateral_obs) "
                              f"{sorted(geometry)} "
                              f"cannot be pooled: one predictor reads one observation scaling")
    offset, episodes = 0, []
    for d in datasets:
        episodes.append(d.episode + offset)
        offset += int(d.episode.max()) + 1 if d.rows else 0
    arrays = {name: np.concatenate([getattr(d, name) for d in datasets]) for name in ARRAYS if name != "episode"}
    return IntentDataset(**arrays, episode=np.concatenate(episodes).astype(np.int32),
                         meta={**datasets[0].meta, "episodes": offset,
                               "style_mix": _same([d.meta.get("style_mix") for d in datasets]),
                               "seed": _same([d.meta.get("seed") for d in datasets]),
                               "pooled": [_meta_summary(d.meta) for d in datasets]})


def _same(values: list[Any]) -> Any:
    """The common value, or None when the pooled recordings differ."""
    return values[0] if all(v == values[0] for v in values) else None


def _geometry(meta: Mapping[str, Any]) -> tuple[float, int, int, bool]:
    env = meta.get("env_config") or {}
    return (float(env.get("perception_radius_m", -1.0)), int(env.get("scenario", {}).get("lanes", -1)),
            int(env.get("max_neighbors", -1)), bool(env.get("lateral_obs", False)))


def record_episodes(env_config: EnvConfig, episodes: int, seed: int, *, policy: str = RECORD_POLICY,
                    progress: Callable[[], None] | None = None) -> IntentDataset:
    """Play ``episodes`` episodes of traffic seed sequence ``seed`` (``reset(seed)``,
    then ``reset()``, as :func:`uamp.experiments.evaluate.run_episodes`) with the
    rule-based ``policy`` driving the AVs, and collect one row per ego and step."""
    if not isinstance(episodes, int) or episodes < 1:
        raise IntentDataError(f"invalid episodes={episodes!r}: at least 1")
    if policy not in RULE_BASED:
        raise IntentDataError(f"invalid policy={policy!r}: one of {', '.join(sorted(RULE_BASED))}")
    config = build_env_config(env_config, dict(getattr(RULE_BASED[policy], "env_overrides", {})))
    driver = RULE_BASED[policy](config)
    recorder = IntentRowRecorder(config)
    episode_seeds: list[int] = []
    env = HighwayEnv(config, seed=seed)
    try:
        for ep in range(episodes):
            obs, infos = env.reset(seed=seed) if ep == 0 else env.reset()
            episode_seeds.append(int(env.episode_seed))
            driver.reset()
            recorder.start_episode(ep)
            while env.agents:
                agents = list(env.agents)
                recorder.record(agents, np.stack([obs[a] for a in agents]), infos)
                obs, _, _, _, infos = env.step(driver.act({a: obs[a] for a in agents}, {a: infos[a] for a in agents}))
                recorder.label(infos)
            if progress:
                progress()
    finally:
        env.close()
    return recorder.dataset(seed=int(seed), episodes=episodes, episode_seeds=episode_seeds, policy=policy,
                            features=list(INTENT_FEATURES), style_mix=list(config.scenario.style_mix),
                            versions=versions())


def record_dataset(env_config: EnvConfig, episodes: int, seed: int, out: Path, *, policy: str = RECORD_POLICY,
                   progress: Callable[[], None] | None = None) -> Path:
    """:func:`record_episodes`, saved to ``out`` (atomically); returns the path."""
    dataset = record_episodes(env_config, episodes, seed, policy=policy, progress=progress)
    dataset.meta["source"] = str(out)
    return save_dataset(dataset, out)


# == sequences ==============================================================================
def ego_sequences(dataset: IntentDataset) -> list[np.ndarray]:
    """Row indices of each ego's consecutive decisions in one episode, in step order."""
    if dataset.rows == 0:
        return []
    order = np.lexsort((dataset.step, dataset.ego, dataset.episode))
    ep, ego, step = dataset.episode[order], dataset.ego[order], dataset.step[order]
    breaks = np.flatnonzero((np.diff(ep) != 0) | (np.diff(ego) != 0) | (np.diff(step) != 1)) + 1
    return np.split(order, breaks)


def previous_slots(dataset: IntentDataset, sequences: Sequence[np.ndarray] | None = None) -> np.ndarray:
    """``[N, K]`` int64: for each HDV slot, the slot of the same vehicle in the ego's
    previous row, or -1 when it was not there (a fresh LSTM state, as the tracker does)."""
    seqs = ego_sequences(dataset) if sequences is None else sequences
    prev = np.full(dataset.hdv_mask.shape, -1, dtype=np.int64)
    cur = np.concatenate([s[1:] for s in seqs]) if seqs else np.zeros(0, np.int64)
    before = np.concatenate([s[:-1] for s in seqs]) if seqs else np.zeros(0, np.int64)
    if len(cur) == 0:
        return prev
    tid, m = dataset.track_ids, dataset.hdv_mask
    same = ((tid[cur][:, :, None] == tid[before][:, None, :]) & m[cur][:, :, None] & m[before][:, None, :]
            & (tid[cur][:, :, None] >= 0))  # [P, K_now, K_before]
    prev[cur] = np.where(same.any(axis=2), same.argmax(axis=2), -1)
    return prev


@dataclass
class _Tensors:
    """The dataset as tensors with one extra all-padding row at index N (for time padding)."""

    features: torch.Tensor
    adjacency: torch.Tensor
    mask: torch.Tensor
    labels: torch.Tensor
    prev: torch.Tensor
    pad: int

    @classmethod
    def of(cls, ds: IntentDataset, prev: np.ndarray) -> "_Tensors":
        def padded(a: np.ndarray, fill: Any) -> torch.Tensor:
            return torch.from_numpy(np.concatenate([a, np.full((1, *a.shape[1:]), fill, dtype=a.dtype)]))

        labels = np.where(ds.labelled, ds.labels, -1).astype(np.int64)
        return cls(padded(np.asarray(ds.features), 0.0), padded(np.asarray(ds.adjacency), False),
                   padded(np.asarray(ds.hdv_mask), False), padded(labels, -1), padded(prev, -1), ds.rows)


def _time_index(seqs: Sequence[np.ndarray], pad: int) -> torch.Tensor:
    """``[T, B]`` row index of each sequence's t-th decision, ``pad`` after its end."""
    t_max = max(len(s) for s in seqs)
    idx = np.full((t_max, len(seqs)), pad, dtype=np.int64)
    for b, s in enumerate(seqs):
        idx[:len(s), b] = s
    return torch.from_numpy(idx)


# == training ================================================================================
@contextlib.contextmanager
def _one_torch_thread() -> Iterator[None]:
    """Run torch on one thread: the per-decision ops are tiny, and on a busy machine
    thread synchronisation made an epoch 80x slower (106 s against 1.3 s, measured)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _seed(*tags: int) -> int:
    return int(np.random.SeedSequence(list(tags)).generate_state(1)[0])


def fit_epochs(model: IntentPredictor, optimiser: torch.optim.Optimizer, dataset: IntentDataset,
               cfg: IntentTrainConfig, *, seed_tags: Sequence[int], epochs: int | None = None,
               sequences: Sequence[np.ndarray] | None = None,
               progress: Callable[[int, float], None] | None = None) -> list[float]:
    """``epochs`` (default ``cfg.epochs``) passes of truncated-BPTT cross-entropy over the
    dataset's ego sequences, updating ``model`` in place with ``optimiser``; sequence order
    from ``(*seed_tags, epoch)``. Returns the mean loss per labelled slot of each epoch.
    Used offline (:func:`train_predictor`) and online during RL, where the trainer calls it
    on each iteration's rollouts.

    Each update is one chunk of ``cfg.chunk_steps`` decisions of ``cfg.batch_sequences``
    sequences: the summed cross-entropy of its labelled slots over their count, the state carried
    into the next chunk detached. A chunk is one :meth:`IntentPredictor.unroll` (the decisions
    stepped by a fused LSTM, not one by one); the loss is the function of the weights that
    stepping :meth:`IntentPredictor.forward` through the chunk gives, up to float summation order.
    """
    seqs = ego_sequences(dataset) if sequences is None else sequences
    if not seqs:
        return []
    data = _Tensors.of(dataset, previous_slots(dataset, seqs))
    losses: list[float] = []
    model.train()
    for epoch in range(cfg.epochs if epochs is None else epochs):
        order = torch.randperm(len(seqs), generator=torch.Generator().manual_seed(_seed(*seed_tags, epoch)))
        total, count = 0.0, 0
        for start in range(0, len(seqs), cfg.batch_sequences):
            idx = _time_index([seqs[i] for i in order[start:start + cfg.batch_sequences].tolist()], data.pad)
            hc = model.initial_state(idx.shape[1], dataset.max_neighbors)
            for c0 in range(0, idx.shape[0], cfg.chunk_steps):
                r = idx[c0:c0 + cfg.chunk_steps]  # [L, B] rows of the chunk's decisions
                y = data.labels[r]
                sel = y >= 0
                labelled = int(sel.sum())
                with torch.set_grad_enabled(labelled > 0):  # a chunk without labels only carries the state on
                    logits, hc = _unroll_rows(model, data, r, hc)
                if labelled:
                    loss = torch.nn.functional.cross_entropy(logits[sel], y[sel], reduction="sum")
                    optimiser.zero_grad()
                    (loss / labelled).backward()
                    torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
                    optimiser.step()
                    total += float(loss.detach())
                    count += labelled
                hc = hc.detach()  # truncated BPTT: the state goes on, its gradient stops here
        losses.append(total / max(count, 1))
        if progress:
            progress(epoch + 1, losses[-1])
    model.eval()
    return losses


def _unroll_rows(model: IntentPredictor, data: _Tensors, rows: torch.Tensor,
                 hc: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The predictor over the decisions ``rows [L, B]`` (row indices of ``data``, ``data.pad`` after a
    sequence's end) from the states ``hc [B, K, 2H]`` of the step before -> (logits ``[L, B, K, A]``,
    the states after the last decision)."""
    mask = data.mask[rows]
    runs = state_runs(data.prev[rows].numpy(), mask.numpy())
    return model.unroll(data.features[rows], hc, mask, data.adjacency[rows], runs)


def train_predictor(dataset: IntentDataset, config: IntentTrainConfig | None = None, *,
                    progress: Callable[[int, float], None] | None = None, **overrides: Any
                    ) -> tuple[IntentPredictor, PredictorConfig, dict[str, Any]]:
    """Train on every labelled HDV slot by cross-entropy; returns (predictor, its
    config, a training summary). ``overrides`` are :class:`IntentTrainConfig`
    fields (``epochs=5, seed=1``). Two runs with the same seed give the same weights."""
    cfg = dataclasses.replace(config or IntentTrainConfig(), **overrides)
    with _one_torch_thread():
        return _train(dataset, cfg, progress)


def _train(dataset: IntentDataset, cfg: IntentTrainConfig, progress: Callable[[int, float], None] | None
           ) -> tuple[IntentPredictor, PredictorConfig, dict[str, Any]]:
    seqs = ego_sequences(dataset)
    n_labels = int(dataset.labelled.sum())
    if n_labels == 0:
        raise IntentDataError("the dataset has no labelled HDV slot to train on (record more episodes)")
    if "env_config" not in dataset.meta:
        raise IntentDataError("the dataset's metadata has no env_config (record it with 'uamp intent record')")
    # A recording made before lateral observations has no lateral_obs in its env config: its
    # features say which inputs it holds.
    env_config = dataclasses.replace(from_dict(EnvConfig, dataset.meta["env_config"]),
                                     lateral_obs=dataset.features.shape[2] == feature_dim(True))
    pcfg = PredictorConfig.for_env(env_config, hidden=cfg.hidden)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(_seed(cfg.seed, 1))
        model = pcfg.build()
    optimiser = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    started = time.perf_counter()
    losses = fit_epochs(model, optimiser, dataset, cfg, seed_tags=(cfg.seed, 2), sequences=seqs, progress=progress)
    model.eval()
    prior = np.bincount(dataset.labels[dataset.labelled].astype(np.int64), minlength=N_PRIMITIVES) / n_labels
    summary = {"train": to_dict(cfg), "loss_per_epoch": losses, "train_labels": n_labels,
               "train_rows": dataset.rows, "train_sequences": len(seqs), "label_prior": prior.tolist(),
               "train_wall_s": time.perf_counter() - started, "dataset_meta": _meta_summary(dataset.meta),
               "versions": versions()}
    return model, pcfg, summary


def _meta_summary(meta: Mapping[str, Any]) -> dict[str, Any]:
    return {k: meta[k] for k in ("seed", "episodes", "policy", "style_mix", "source", "pooled") if k in meta}


PREDICT_CHUNK_STEPS = 64
"""decisions per :meth:`IntentPredictor.unroll` when predicting: its runs are laid out padded to the
longest, so whole recorded sequences at once would hold [longest run, runs, H] floats"""


def predict_dataset(model: IntentPredictor, dataset: IntentDataset, *, batch_sequences: int = 256) -> np.ndarray:
    """Intent distributions ``[N, K, A]`` of every row, each ego sequence unrolled from its start
    (``batch_sequences`` sequences side by side, :data:`PREDICT_CHUNK_STEPS` decisions per unroll,
    the state carried on)."""
    seqs = ego_sequences(dataset)
    data = _Tensors.of(dataset, previous_slots(dataset, seqs))
    out = np.zeros((dataset.rows, dataset.max_neighbors, model.n_intents), dtype=np.float32)
    model.eval()
    with torch.no_grad(), _one_torch_thread():
        for start in range(0, len(seqs), batch_sequences):
            idx = _time_index(seqs[start:start + batch_sequences], data.pad)
            hc = model.initial_state(idx.shape[1], dataset.max_neighbors)
            for c0 in range(0, idx.shape[0], PREDICT_CHUNK_STEPS):
                r = idx[c0:c0 + PREDICT_CHUNK_STEPS]
                logits, hc = _unroll_rows(model, data, r, hc)
                real = r < data.pad
                out[r[real].numpy()] = intent_probs(logits, data.mask[r])[real].numpy()
    return out


# == metrics (pure numpy) ======================================================================
def _check(probs: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    probs = np.asarray(probs, dtype=np.float64)
    labels = np.asarray(labels, dtype=np.int64)
    if probs.ndim != 2 or labels.shape != probs.shape[:1]:
        raise ValueError(f"probs must be [M, A] and labels [M], got {probs.shape} and {labels.shape}")
    return probs, labels


def accuracy(probs: np.ndarray, labels: np.ndarray) -> float:
    """Share of samples whose most probable class is the label (ties: lowest index)."""
    probs, labels = _check(probs, labels)
    return float(np.mean(probs.argmax(axis=1) == labels)) if len(labels) else math.nan


def negative_log_likelihood(probs: np.ndarray, labels: np.ndarray, floor: float = 1e-12) -> float:
    """Mean ``-ln p(label)`` [nats]; probabilities are floored at ``floor`` so a confident miss stays finite."""
    probs, labels = _check(probs, labels)
    if not len(labels):
        return math.nan
    return float(-np.mean(np.log(np.maximum(probs[np.arange(len(labels)), labels], floor))))


def brier_score(probs: np.ndarray, labels: np.ndarray) -> float:
    """Mean over samples of ``sum_c (p_c - 1[c = label])^2``, in [0, 2]."""
    probs, labels = _check(probs, labels)
    if not len(labels):
        return math.nan
    onehot = np.eye(probs.shape[1])[labels]
    return float(np.mean(np.sum((probs - onehot) ** 2, axis=1)))


def reliability_bins(probs: np.ndarray, labels: np.ndarray, bins: int = 10) -> dict[str, np.ndarray]:
    """Per equal-width bin of top-label confidence: ``count``, mean ``confidence``
    and ``accuracy`` (nan where empty), and the bin ``edges`` [bins + 1]."""
    probs, labels = _check(probs, labels)
    conf = probs.max(axis=1)
    hit = (probs.argmax(axis=1) == labels).astype(np.float64)
    b = np.minimum((conf * bins).astype(np.int64), bins - 1)  # [b/bins, (b+1)/bins); 1.0 in the last bin
    count = np.bincount(b, minlength=bins).astype(np.int64)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_conf = np.bincount(b, weights=conf, minlength=bins) / count
        acc = np.bincount(b, weights=hit, minlength=bins) / count
    return {"edges": np.linspace(0.0, 1.0, bins + 1), "count": count, "confidence": mean_conf, "accuracy": acc}


def expected_calibration_error(probs: np.ndarray, labels: np.ndarray, bins: int = 10) -> float:
    """``sum_b n_b / M * |accuracy_b - confidence_b|`` over equal-width confidence bins (top label)."""
    rb = reliability_bins(probs, labels, bins)
    total = rb["count"].sum()
    if total == 0:
        return math.nan
    filled = rb["count"] > 0
    return float(np.sum(rb["count"][filled] / total * np.abs(rb["accuracy"][filled] - rb["confidence"][filled])))


def constant_accuracy(labels: np.ndarray, cls: int) -> float:
    """Accuracy of always predicting ``cls``."""
    labels = np.asarray(labels)
    return float(np.mean(labels == cls)) if len(labels) else math.nan


def majority_class(labels: np.ndarray, n_classes: int = N_PRIMITIVES) -> int:
    return int(np.bincount(np.asarray(labels, dtype=np.int64), minlength=n_classes).argmax())


def normalized_entropy(probs: np.ndarray) -> np.ndarray:
    """``H(p) / ln A`` of each distribution ``[..., A]`` in [0, 1] (0 for an all-zero padding row)."""
    p = np.asarray(probs, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = -np.sum(np.where(p > 0, p * np.log(p), 0.0), axis=-1)
    return h / math.log(p.shape[-1])


LANE_CHANGES = (int(Primitive.LEFT), int(Primitive.RIGHT))
"""the primitives that are lane changes: the intents that can hurt the ego, and the rare ones"""
TARGET_PRECISION = 0.5
"""the precision at which :func:`lane_change_metrics` gives the best recall"""


def lane_change_metrics(probs: np.ndarray, labels: np.ndarray) -> dict[str, float]:
    """How well the predictor sees lane changes coming, as a detector of the event "this HDV changes
    lane (either way) in the next interval" scored by P(left) + P(right):

    - ``lane_change_share``: the event's share of the labels;
    - ``lane_change_recall`` / ``lane_change_precision`` when the score is at least 0.5 (the
      distribution's own verdict: a lane change is more likely than not);
    - ``lane_change_recall_at_precision``: the best recall over thresholds whose precision is
      at least :data:`TARGET_PRECISION` (0 if none reaches it);
    - ``lane_change_auc``: the ROC AUC of the score.

    NaN where a figure has no denominator (no lane change, or none predicted)."""
    probs, labels = _check(probs, labels)
    event = np.isin(labels, LANE_CHANGES)
    score = probs[:, list(LANE_CHANGES)].sum(axis=1)
    n_event = int(event.sum())
    said = score >= 0.5
    out = {"lane_change_share": float(event.mean()) if len(event) else math.nan,
           "lane_change_recall": float((said & event).sum() / n_event) if n_event else math.nan,
           "lane_change_precision": float((said & event).sum() / said.sum()) if said.any() else math.nan,
           "lane_change_auc": metrics.roc_auc(score, event) if len(event) else math.nan}
    if n_event:
        order = np.argsort(-score, kind="stable")
        hits = np.cumsum(event[order])  # true positives when the top k are called lane changes
        k = np.arange(1, len(order) + 1)
        last_of_tie = np.r_[score[order][1:] != score[order][:-1], True]  # a threshold takes whole ties
        ok = last_of_tie & (hits / k >= TARGET_PRECISION)
        out["lane_change_recall_at_precision"] = float(hits[ok].max() / n_event) if ok.any() else 0.0
    else:
        out["lane_change_recall_at_precision"] = math.nan
    return out


def classification_metrics(probs: np.ndarray, labels: np.ndarray, bins: int = 10) -> dict[str, Any]:
    """Accuracy, NLL, Brier, ECE, the lane-change detection figures (:func:`lane_change_metrics`),
    and the constant baselines (majority class of these labels, always keep; neither ever predicts
    a lane change, so their lane-change recall is 0) on one set of samples."""
    probs, labels = _check(probs, labels)
    out: dict[str, Any] = {"samples": int(len(labels)), "accuracy": accuracy(probs, labels),
                           "nll": negative_log_likelihood(probs, labels), "brier": brier_score(probs, labels),
                           "ece": expected_calibration_error(probs, labels, bins),
                           "keep_accuracy": constant_accuracy(labels, int(Primitive.KEEP)),
                           **lane_change_metrics(probs, labels)}
    if len(labels):
        cls = majority_class(labels, probs.shape[1])
        out.update(majority_class=ACTIONS[cls], majority_accuracy=constant_accuracy(labels, cls),
                   label_shares=(np.bincount(labels, minlength=probs.shape[1]) / len(labels)).tolist())
    else:
        out.update(majority_class=None, majority_accuracy=math.nan, label_shares=[math.nan] * probs.shape[1])
    return out


# == foreseen or seen: lane changes by lead time ==================================================
LEADS_S: tuple[int, ...] = (0, 1, 2)
"""lead times [s] before a lane change's lateral motion shows at which :func:`lane_change_by_lead`
scores the predictor: 0 is the first decision that shows the motion, 1 and 2 come before any"""
LATERAL_MOTION_MPS = 0.1
"""lateral speed above which a vehicle moves sideways [m/s]: an HDV changing lane moves at
3.2 m / ``lane_change_duration_s`` (0.8 m/s for 4 s), one keeping its lane at 0"""
_VLAT = FEATURE_DIM + LATERAL_INTENT_FEATURES.index("vlat")
_BLINKER = FEATURE_DIM + LATERAL_INTENT_FEATURES.index("blinker")


def lateral_motion(features: np.ndarray) -> np.ndarray:
    """``[N, K]`` bool: the slot's vehicle moves sideways (|lateral speed| > :data:`LATERAL_MOTION_MPS`)
    in features ``[N, K, F]`` that hold the :data:`LATERAL_INTENT_FEATURES`."""
    return np.abs(features[..., _VLAT] * LATERAL_SPEED_SCALE_MPS) > LATERAL_MOTION_MPS


def _tracks(dataset: IntentDataset) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The HDV slots of ``dataset`` in track order, as (rows, slots, first, last) ``[E]``: a track is one
    ego's one HDV over consecutive decisions (episode, ego, track id, step), and ``first`` / ``last``
    are the positions of each element's track's first and last element."""
    rows, slots = np.nonzero(dataset.hdv_mask)
    key = np.stack([dataset.episode[rows], dataset.ego[rows], dataset.track_ids[rows, slots], dataset.step[rows]])
    order = np.lexsort(key[::-1])
    key = key[:, order]
    cut = np.flatnonzero(np.any(np.diff(key[:3], axis=1) != 0, axis=0) | (np.diff(key[3]) != 1)) + 1
    begins, ends = np.r_[0, cut], np.r_[cut, len(order)]
    track = np.repeat(np.arange(len(begins)), ends - begins)
    return rows[order], slots[order], begins[track], ends[track] - 1


@dataclass(frozen=True)
class LeadSamples:
    """What :func:`lane_change_by_lead` counts, from one dataset (:func:`lead_samples`) or several
    (:meth:`concat`); styles are :data:`STYLE_CODE` codes."""

    style: np.ndarray
    """[M] style of the vehicle of each manoeuvre whose start was seen"""
    observed: np.ndarray
    """[M, leads] the decision at that lead lies in the track (not before its first decision)"""
    said: np.ndarray
    """[M, leads] and the predictor called a lane change there (P(left) + P(right) >= 0.5)"""
    blinker: np.ndarray
    """[M, leads] and the vehicle's blinker was on there"""
    unseen: np.ndarray
    """[U] style of the vehicle of each manoeuvre already under way at its track's first decision"""
    quiet: np.ndarray
    """[B] style of the vehicle of each quiet decision: no lateral motion, none starting within the
    largest lead, the track observed that long"""
    alarm: np.ndarray
    """[B] the predictor called a lane change at that quiet decision (a false alarm)"""

    @classmethod
    def concat(cls, parts: Sequence["LeadSamples"]) -> "LeadSamples":
        return cls(**{f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in dataclasses.fields(cls)})


def lead_samples(dataset: IntentDataset, probs: np.ndarray, lead_steps: Sequence[int]) -> LeadSamples:
    """The manoeuvres and quiet decisions of ``dataset`` (with lateral features), and the calls of the
    predictions ``probs [N, K, A]`` (:func:`predict_dataset`) ``lead_steps`` decisions before each
    manoeuvre's start (:func:`lane_change_by_lead` defines them)."""
    rows, slots, first, last = _tracks(dataset)
    idx = np.arange(len(rows))
    moving = lateral_motion(dataset.features)[rows, slots]
    said = probs[rows, slots][:, list(LANE_CHANGES)].sum(axis=-1) >= 0.5
    blinker = dataset.features[rows, slots, _BLINKER] != 0
    style = dataset.styles[rows, slots].astype(np.int64)
    still_before = (idx > first) & ~np.r_[True, moving[:-1]]
    start = moving & still_before
    s = np.flatnonzero(start)
    at = s[:, None] - np.asarray(lead_steps, dtype=np.int64)[None, :]
    observed = at >= first[s][:, None]
    at = np.where(observed, at, s[:, None])
    horizon = max(lead_steps)
    next_start = np.minimum.accumulate(np.where(start, idx, len(idx))[::-1])[::-1]
    quiet = ~moving & (last - idx >= horizon) & (next_start - idx > horizon)
    return LeadSamples(style=style[s], observed=observed, said=said[at] & observed, blinker=blinker[at] & observed,
                       unseen=style[moving & (idx == first)], quiet=style[quiet], alarm=said[quiet])


def lane_change_by_lead(samples: LeadSamples, style: int | None = None,
                        leads_s: Sequence[int] = LEADS_S) -> dict[str, Any]:
    """Whether lane changes are foreseen or only seen under way: recall and precision of the
    lane-change call (P(left) + P(right) >= 0.5, as in :func:`lane_change_metrics`) at each lead
    time before a manoeuvre's lateral motion shows, over ``samples`` (of one ``style``, or all).

    A track is one ego's one HDV over consecutive decisions (the predictor's state lives as long).
    A manoeuvre is a run of decisions of a track at which the HDV moves sideways (|lateral speed|
    > :data:`LATERAL_MOTION_MPS`, as the observation records it); its start is the run's first
    decision, counted only when the track has the decision before it, without lateral motion
    (else ``start_unseen``). The motion began within the interval before the start; the lane
    index switches 2 s into a 4 s manoeuvre, so the label says "lane change" at the decision
    after the start (at the start itself when the motion began right after the decision before
    it). The decision at lead L is the L-th before the start (at 1 s decisions, L s): lead 0 is
    the start, the motion visible for up to 1 s; at leads 1 and 2 nothing moves sideways yet,
    though the blinker may be on. The labels do not enter.

    - ``leads[L]["recall"]``: the share of manoeuvres called a lane change at lead L, over those
      whose lead-L decision lies in their track (``manoeuvres``); the others are ``left_out``.
    - ``leads[L]["precision"]``: hits at lead L / (hits at lead L + ``false_alarms``), the false
      alarms being the calls at ``quiet_decisions``: no lateral motion, no manoeuvre starting
      within the largest lead, the track observed that long. Calls at other leads and during a
      manoeuvre count neither way: the precision of a caller that speaks only at lead-L decisions
      and quiet ones; the false alarms are the same at every lead, so it changes with the hits.
    - ``leads[L]["blinker_share"]``: the share of the counted manoeuvres whose blinker was on at lead L.

    A manoeuvre counts once per ego that tracked its start, as :func:`lane_change_metrics` counts
    slots. NaN where a figure has no denominator."""
    def of_style(codes: np.ndarray) -> np.ndarray:
        return np.ones(len(codes), bool) if style is None else codes == style

    m, q = of_style(samples.style), of_style(samples.quiet)
    alarms = int(samples.alarm[q].sum())
    leads: dict[str, dict[str, Any]] = {}
    for i, lead in enumerate(leads_s):
        seen = samples.observed[m, i]
        n, hits, blinks = int(seen.sum()), int(samples.said[m, i].sum()), int(samples.blinker[m, i].sum())
        leads[f"{lead:g}"] = {"manoeuvres": n, "left_out": int((~seen).sum()),
                              "recall": hits / n if n else math.nan,
                              "precision": hits / (hits + alarms) if hits + alarms else math.nan,
                              "blinker_share": blinks / n if n else math.nan}
    return {"manoeuvres": int(m.sum()), "start_unseen": int(of_style(samples.unseen).sum()),
            "quiet_decisions": int(q.sum()), "false_alarms": alarms, "leads": leads}


def lead_steps(meta: Mapping[str, Any], source: str, leads_s: Sequence[int] = LEADS_S) -> list[int]:
    """The lead times ``leads_s`` [s] in decisions of the recording ``source`` with metadata ``meta``."""
    interval = float((meta.get("env_config") or {}).get("decision_interval_s", EnvConfig.decision_interval_s))
    steps = [round(lead / interval) for lead in leads_s]
    if any(abs(k * interval - lead) > 1e-9 for k, lead in zip(steps, leads_s)):
        raise IntentDataError(f"dataset {source} decides every {interval:g} s: the lead times {tuple(leads_s)} s "
                              f"need a decision interval that divides them (decision_interval_s)")
    return steps


# == evaluation ================================================================================
@dataclass(frozen=True)
class IntentEvaluation:
    """Figures of :func:`evaluate_predictor` and the pooled labelled samples they come from."""

    summary: dict[str, Any]
    """JSON-ready figures: overall, per_style, train_prior, datasets, reliability, lane_change_by_lead_s"""
    probs: np.ndarray
    """[M, A] predicted distributions of the labelled HDV slots"""
    labels: np.ndarray
    """[M] their ground-truth primitives"""
    styles: np.ndarray
    """[M] their style codes (STYLE_CODE)"""


def evaluate_predictor(model: IntentPredictor, datasets: Mapping[str, IntentDataset], *,
                       label_prior: Sequence[float] | None = None, alpha_per_m: float = DEFAULT_ALPHA_PER_M,
                       bins: int = 10) -> IntentEvaluation:
    """Metrics of ``model`` on labelled HDV slots, pooled over ``datasets`` and per
    driving style; per dataset (one style mix each) the mean normalised entropy of
    every tracked HDV and the mean ε per ego decision with proximity decay
    ``alpha_per_m`` [1/m] (:func:`uamp.uncertainty.epsilon`); with lateral features, the
    lane changes by lead time before their lateral motion (:func:`lane_change_by_lead`),
    overall and per style (``lane_change_by_lead_s``, None without them)."""
    if not datasets:
        raise IntentDataError("no dataset to evaluate on")
    pooled_p, pooled_y, pooled_s = [], [], []
    per_dataset, lead_parts = [], []
    lateral = model.feature_dim == feature_dim(True)
    for name, ds in datasets.items():
        if ds.features.shape[2] != model.feature_dim:
            raise IntentDataError(f"dataset {name} has {ds.features.shape[2]} features per slot, the predictor "
                                  f"takes {model.feature_dim}")
        probs = predict_dataset(model, ds)
        if lateral:
            lead_parts.append(lead_samples(ds, probs, lead_steps(ds.meta, name)))
        lab = ds.labelled
        pooled_p.append(probs[lab])
        pooled_y.append(ds.labels[lab].astype(np.int64))
        pooled_s.append(ds.styles[lab].astype(np.int64))
        ent = normalized_entropy(probs)[ds.hdv_mask]
        row: dict[str, Any] = {"name": name, "style_mix": ds.meta.get("style_mix"), "episodes": ds.meta.get("episodes"),
                               "seed": ds.meta.get("seed"), "rows": ds.rows, "labelled": int(lab.sum()),
                               "accuracy": accuracy(probs[lab], ds.labels[lab]),
                               "mean_normalized_entropy": float(ent.mean()) if ent.size else math.nan,
                               "mean_epsilon": None}
        has_hdv = ds.hdv_mask.any(axis=1)
        dist = np.where(ds.hdv_mask, ds.dist_m, 0.0).astype(np.float32)
        eps = np.asarray(epsilon(probs[has_hdv], dist[has_hdv], ds.hdv_mask[has_hdv], alpha_per_m), dtype=float)
        row["mean_epsilon"] = float(eps.mean()) if eps.size else math.nan
        per_dataset.append(row)
    p, y, s = np.concatenate(pooled_p), np.concatenate(pooled_y), np.concatenate(pooled_s)
    result: dict[str, Any] = {"overall": classification_metrics(p, y, bins),
                              "per_style": {style: classification_metrics(p[s == code], y[s == code], bins)
                                            for style, code in STYLE_CODE.items()},
                              "datasets": per_dataset, "alpha_per_m": alpha_per_m,
                              "reliability": {k: v.tolist() for k, v in reliability_bins(p, y, bins).items()},
                              "lane_change_by_lead_s": _by_lead(LeadSamples.concat(lead_parts)) if lateral else None}
    if label_prior is not None and len(y):
        prior = np.broadcast_to(np.asarray(label_prior, dtype=np.float64), p.shape)
        result["train_prior"] = {"accuracy": accuracy(prior, y), "nll": negative_log_likelihood(prior, y),
                                 "brier": brier_score(prior, y), "ece": expected_calibration_error(prior, y, bins)}
    return IntentEvaluation(result, p, y, s)


def _by_lead(samples: LeadSamples) -> dict[str, Any]:
    """:func:`lane_change_by_lead` overall and per style, with the threshold of lateral motion."""
    return {"overall": lane_change_by_lead(samples),
            "per_style": {style: lane_change_by_lead(samples, code) for style, code in STYLE_CODE.items()},
            "lateral_motion_mps": LATERAL_MOTION_MPS}


def plot_reliability(probs: np.ndarray, labels: np.ndarray, styles: np.ndarray, path: Path, *,
                     bins: int = 10, title: str = "intent predictor reliability") -> list[Path]:
    """Reliability diagram (accuracy against confidence per bin, overall bars and
    per-style lines, sample counts below), written atomically as PNG and PDF
    (``path`` and the same name with the other suffix). Returns both paths."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    path = Path(path)
    fig = Figure(figsize=(5.0, 5.6))
    ax, ax_n = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    rb = reliability_bins(probs, labels, bins)
    centers = (rb["edges"][:-1] + rb["edges"][1:]) / 2
    width = 1.0 / bins
    ax.plot([0, 1], [0, 1], ls="--", color="0.5", lw=1, label="perfect calibration")
    ax.bar(centers, np.nan_to_num(rb["accuracy"]), width=width * 0.9, color="tab:blue", alpha=0.6,
           label=f"all (ECE {expected_calibration_error(probs, labels, bins):.3f})")
    for style, code in STYLE_CODE.items():
        sel = styles == code
        if sel.sum() == 0:
            continue
        rs = reliability_bins(probs[sel], labels[sel], bins)
        ax.plot(rs["confidence"], rs["accuracy"], marker="o", ms=3, lw=1,
                label=f"{style} (ECE {expected_calibration_error(probs[sel], labels[sel], bins):.3f})")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_ylabel("accuracy")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    ax_n.bar(centers, rb["count"], width=width * 0.9, color="0.4")
    ax_n.set_yscale("log")
    ax_n.set_xlabel("top-label confidence")
    ax_n.set_ylabel("samples")
    fig.tight_layout()
    other = ".pdf" if path.suffix.lower() != ".pdf" else ".png"
    written = []
    for target in (path if path.suffix else path.with_suffix(".png"), path.with_suffix(other)):
        with atomic_path(target) as tmp:
            fig.savefig(tmp, format=target.suffix.lstrip(".").lower(), dpi=150)
        written.append(target)
    return written
