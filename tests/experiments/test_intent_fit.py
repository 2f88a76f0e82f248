"""The predictor's truncated-BPTT fit (``fit_epochs``) against a per-decision reference.

:func:`per_step_fit_epochs` is the fit as it was written before the fused unroll: the predictor's
``forward`` called once per decision, the state carried slot to slot by a gather, chunks of
``chunk_steps`` decisions, one Adam step per chunk. The production fit must be the same function
of the weights (same batches, chunks and order), so both must end on the same weights and losses
to float32 summation order.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from uamp.experiments import intent as I
from uamp.models.intent import IntentPredictor


def _seed(*tags: int) -> int:
    return int(np.random.SeedSequence(list(tags)).generate_state(1)[0])


def per_step_fit_epochs(model: IntentPredictor, optimiser: torch.optim.Optimizer, dataset: I.IntentDataset,
                        cfg: I.IntentTrainConfig, *, seed_tags: tuple[int, ...], epochs: int) -> list[float]:
    """The reference: one ``model(...)`` call per decision of each chunk."""
    seqs = I.ego_sequences(dataset)
    prev = torch.from_numpy(I.previous_slots(dataset, seqs))
    feats, adj = torch.from_numpy(dataset.features), torch.from_numpy(dataset.adjacency)
    mask = torch.from_numpy(dataset.hdv_mask)
    labels = torch.from_numpy(np.where(dataset.labelled, dataset.labels, -1).astype(np.int64))
    k = dataset.max_neighbors
    losses = []
    model.train()
    for epoch in range(epochs):
        order = torch.randperm(len(seqs), generator=torch.Generator().manual_seed(_seed(*seed_tags, epoch)))
        total, count = 0.0, 0
        for start in range(0, len(seqs), cfg.batch_sequences):
            batch = [seqs[i] for i in order[start:start + cfg.batch_sequences].tolist()]
            t_max = max(len(s) for s in batch)
            hc = model.initial_state(len(batch), k)
            for c0 in range(0, t_max, cfg.chunk_steps):
                loss, labelled = torch.zeros(()), 0
                for t in range(c0, min(c0 + cfg.chunk_steps, t_max)):
                    alive = torch.tensor([t < len(s) for s in batch])
                    r = torch.tensor([int(s[t]) if t < len(s) else 0 for s in batch])
                    m = mask[r] & alive[:, None]
                    p = torch.where(alive[:, None], prev[r], -1)
                    carried = torch.gather(hc, 1, p.clamp(min=0).unsqueeze(-1).expand(-1, -1, hc.shape[-1]))
                    logits, hc = model(feats[r], carried * (p >= 0).unsqueeze(-1), m, adj[r])
                    y = torch.where(m, labels[r], -1)
                    sel = y >= 0
                    if bool(sel.any()):
                        loss = loss + torch.nn.functional.cross_entropy(logits[sel], y[sel], reduction="sum")
                        labelled += int(sel.sum())
                if labelled:
                    optimiser.zero_grad()
                    (loss / labelled).backward()
                    torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
                    optimiser.step()
                    total += float(loss.detach())
                    count += labelled
                hc = hc.detach()
        losses.append(total / max(count, 1))
    model.eval()
    return losses


def random_dataset(rng: np.random.Generator, *, egos: int = 9, k: int = 5, f: int = 7) -> I.IntentDataset:
    """Ego sequences of 1-23 decisions (ego 0's split in two by a gap in its steps) over a pool of
    vehicles that enter, leave, come back and change slots; some HDV slots unlabelled, some AVs."""
    rows: dict[str, list] = {n: [] for n in ("tracks", "ego", "step")}
    for ego in range(egos):
        n_steps = int(rng.integers(8 if ego == 0 else 1, 24))
        steps = np.arange(n_steps) + (np.arange(n_steps) >= n_steps // 2) * (3 if ego == 0 else 0)
        for step in steps:
            present = rng.permutation(12)[:int(rng.integers(0, k + 1))]  # a vehicle in one slot at most
            slots = np.full(k, -1)
            slots[rng.permutation(k)[:len(present)]] = present
            rows["tracks"].append(slots)
            rows["ego"].append(ego)
            rows["step"].append(step)
    tracks = np.array(rows["tracks"], dtype=np.int32)
    n = len(tracks)
    hdv = (tracks >= 0) & (tracks != 11)  # vehicle 11 is an AV
    labels = np.where(hdv & (rng.random((n, k)) < 0.8), rng.integers(0, 5, (n, k)), -1).astype(np.int8)
    return I.IntentDataset(
        features=(rng.normal(size=(n, k, f)) * hdv[..., None]).astype(np.float32),
        adjacency=rng.random((n, k, k)) < 0.5, hdv_mask=hdv, track_ids=tracks, labels=labels,
        styles=np.where(hdv, 1, -1).astype(np.int8), dist_m=np.where(tracks >= 0, 10.0, np.inf).astype(np.float32),
        episode=np.zeros(n, np.int32), ego=np.array(rows["ego"], np.int32), step=np.array(rows["step"], np.int32),
        meta={"format": I.DATA_FORMAT, "version": I.DATA_VERSION})


@pytest.fixture(autouse=True)
def one_torch_thread():
    """As the trainer fits: tiny ops, one thread (two wait on each other on a busy machine)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.mark.parametrize("batch_sequences, chunk_steps", [(4, 5), (3, 20), (16, 7)])
def test_the_fused_fit_ends_on_the_weights_of_the_per_step_fit(batch_sequences, chunk_steps):
    dataset = random_dataset(np.random.default_rng(batch_sequences * 100 + chunk_steps))
    cfg = I.IntentTrainConfig(hidden=8, lr=3e-3, batch_sequences=batch_sequences, chunk_steps=chunk_steps)
    torch.manual_seed(3)
    fused = IntentPredictor(7, hidden=8)
    reference = IntentPredictor(7, hidden=8)
    reference.load_state_dict(fused.state_dict())
    start = {name: p.clone() for name, p in fused.state_dict().items()}
    opt_fused = torch.optim.Adam(fused.parameters(), lr=cfg.lr)
    opt_reference = torch.optim.Adam(reference.parameters(), lr=cfg.lr)
    got = I.fit_epochs(fused, opt_fused, dataset, cfg, seed_tags=(0, 6, 1), epochs=3)
    want = per_step_fit_epochs(reference, opt_reference, dataset, cfg, seed_tags=(0, 6, 1), epochs=3)
    assert len(I.ego_sequences(dataset)) == 10  # ego 0's gap splits it in two
    np.testing.assert_allclose(got, want, rtol=1e-6)
    for (name, p), q in zip(fused.state_dict().items(), reference.state_dict().values()):
        np.testing.assert_allclose(p.numpy(), q.numpy(), atol=2e-6, err_msg=name)
    # both moved well beyond the tolerance, so equal weights are not both untouched ones
    assert max(float((p - start[name]).abs().max()) for name, p in fused.state_dict().items()) > 1e-2


def per_step_predict(model: IntentPredictor, dataset: I.IntentDataset) -> np.ndarray:
    """The reference prediction: each ego sequence alone, one ``model(...)`` call per decision."""
    prev = torch.from_numpy(I.previous_slots(dataset))
    feats, adj = torch.from_numpy(dataset.features), torch.from_numpy(dataset.adjacency)
    mask = torch.from_numpy(dataset.hdv_mask)
    out = np.zeros((dataset.rows, dataset.max_neighbors, 5), dtype=np.float32)
    with torch.no_grad():
        for seq in I.ego_sequences(dataset):
            hc = model.initial_state(1, dataset.max_neighbors)
            for row in seq.tolist():
                p = prev[row:row + 1]
                carried = torch.gather(hc, 1, p.clamp(min=0).unsqueeze(-1).expand(-1, -1, hc.shape[-1]))
                logits, hc = model(feats[row:row + 1], carried * (p >= 0).unsqueeze(-1), mask[row:row + 1],
                                   adj[row:row + 1])
                out[row] = torch.softmax(logits, -1)[0].numpy() * dataset.hdv_mask[row][:, None]
    return out


def test_predict_dataset_is_the_per_step_prediction(monkeypatch):
    monkeypatch.setattr(I, "PREDICT_CHUNK_STEPS", 4)  # several unrolls per sequence, the state carried across
    dataset = random_dataset(np.random.default_rng(8))
    torch.manual_seed(8)
    model = IntentPredictor(7, hidden=8).eval()
    got = I.predict_dataset(model, dataset, batch_sequences=3)
    want = per_step_predict(model, dataset)
    assert max(len(s) for s in I.ego_sequences(dataset)) > 3 * 4
    np.testing.assert_allclose(got, want, atol=1e-6)
    np.testing.assert_allclose(got.sum(-1), dataset.hdv_mask.astype(np.float32), atol=1e-5)
