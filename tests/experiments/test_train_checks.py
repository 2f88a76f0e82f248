"""The held-out checks during training play on the rollout workers beside the next iteration's
collection (the same weights), and give the figures of a direct evaluation of those weights on
the same held-out episodes; a run stopped before a check ended plays it on resume and ends as an
uninterrupted one."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest
import torch

from uamp.algos.checkpoint import LearnedPolicy, learner_from_checkpoint, load_checkpoint
from uamp.algos.ppo import PPOConfig
from uamp.atomic import jsonable
from uamp.config import EnvConfig, from_dict
from uamp.env.rewards import reward_terms
from uamp.experiments import train as train_mod
from uamp.experiments.evaluate import EpisodeResult, evaluate_policies
from uamp.experiments.train import EVAL_FN, EVAL_SEED_BASE, TrainConfig, Trainer, read_metrics
from uamp.experiments.workers import WorkerPool
from uamp.metrics import RETURN_KEYS, REWARD_TERMS, Trip
from uamp.primitives import ACTIONS
from uamp.scenarios import env_config_for

# A high learning rate, so that one iteration changes what the greedy policy does and a check of
# the wrong iteration's weights shows in its figures (asserted below, not assumed).
FAST_PPO = PPOConfig(hidden=(32, 32), epochs=2, minibatches=2, chunk_len=5, lr=0.02)
ROLLOUT_FN = "uamp.experiments.train:rollout_job"


def _config(small, **kw) -> TrainConfig:
    base = dict(method="rmappo", overrides=dict(small), total_steps=100_000, workers=2, episodes_per_iteration=2,
                eval_every=1, eval_episodes=3, ppo=FAST_PPO, seed=5)
    base.update(kw)
    return TrainConfig(**base)


@pytest.fixture
def pool_runs(monkeypatch) -> list[list[str]]:
    """The task functions of every WorkerPool.run call of this process, in order."""
    calls: list[list[str]] = []
    real = WorkerPool.run

    def run(self, tasks, **kw):
        calls.append([t.fn for t in tasks])
        return real(self, tasks, **kw)

    monkeypatch.setattr(WorkerPool, "run", run)
    return calls


@pytest.fixture
def checkpoints(monkeypatch, tmp_path) -> Path:
    """A folder that keeps a copy of every ``latest.pt`` the trainer saves, as ``ITERATION.pt``."""
    keep = tmp_path / "kept"
    keep.mkdir()
    real = train_mod.save_checkpoint

    def save(path, learner, **kw):
        out = real(path, learner, **kw)
        if Path(path).name == "latest.pt":
            shutil.copy(path, keep / f"{kw['iteration']}.pt")
        return out

    monkeypatch.setattr(train_mod, "save_checkpoint", save)
    return keep


def _eval_figures(row) -> dict:
    return {k: v for k, v in row.items() if k.startswith("eval/")}


def _direct_figures(checkpoint: Path, trainer: Trainer, episodes: int) -> dict:
    """The check's figures from a direct evaluation (uamp.experiments.evaluate, in this process) of
    the checkpoint's weights on held-out episodes EVAL_SEED_BASE + k, one episode each, under the
    scenario's standard reward."""
    payload = load_checkpoint(checkpoint)
    method = trainer.config.method
    policy = LearnedPolicy(learner_from_checkpoint(payload, method=method), method, trainer.env_config)
    s = evaluate_policies({method: policy}, trainer.check_env_config, episodes=1,
                          seeds=[EVAL_SEED_BASE + k for k in range(episodes)])[method]
    figures = {f"eval/{k}": s[k] for k in ("R_success", "V_avg", "T_travel", "J_acc", "collisions", "timeouts",
                                            "av_trips", *RETURN_KEYS, "degenerate")}
    figures.update({f"eval/actions/{a}": n for a, n in s["action_histogram"].items()})
    figures.update({f"eval/match/{r}": share for r, share in s["reference_match"].items()})
    return jsonable(figures)  # as metrics.jsonl holds them (a nan is null)


def test_checks_play_beside_the_next_collection_with_the_figures_of_a_direct_evaluation(
        small, tmp_path, pool_runs, checkpoints):
    cfg = _config(small)
    trainer = Trainer(cfg, tmp_path / "run")
    seen: list[int] = []
    last = trainer.run(progress=lambda row: seen.append(row["iteration"]), stop_after_iterations=3)
    rows = read_metrics(tmp_path / "run")
    assert [r["iteration"] for r in rows] == [1, 2, 3] and seen == [1, 2, 3]
    assert all("eval/R_success" in r for r in rows) and last == rows[-1]
    # Iteration k's check joins iteration k + 1's collection, one task per episode (free workers
    # share them out), first; the last iteration's check runs on its own before the run ends.
    check, collect = [EVAL_FN] * cfg.eval_episodes, [ROLLOUT_FN] * cfg.episodes_per_iteration
    assert pool_runs == [collect, check + collect, check + collect, check]
    figures = {r["iteration"]: _eval_figures(r) for r in rows}
    for it, got in figures.items():
        assert got == _direct_figures(checkpoints / f"{it}.pt", trainer, cfg.eval_episodes), it
    # The weights of each iteration act differently on the held-out traffic, so the comparison
    # above tells a check of the wrong iteration's weights from the right one.
    actions = [tuple(figures[it][f"eval/actions/{a}"] for a in ACTIONS) for it in (1, 2, 3)]
    assert len(set(actions)) == 3, actions


def test_a_run_stopped_before_its_check_ended_plays_it_on_resume_and_ends_identical(small, tmp_path, pool_runs):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = _config(small, workers=1, eval_every=2, eval_episodes=2)
    Trainer(cfg, tmp_path / "straight").run(stop_after_iterations=3)
    straight = read_metrics(tmp_path / "straight")
    assert [("eval/R_success" in r) for r in straight] == [False, True, False]

    stopped = Trainer(cfg, tmp_path / "resumed")

    def interrupt(_pool, _episode) -> None:
        if stopped.iteration == 2:  # iteration 3's collection: iteration 2's check has been played, not merged
            raise KeyboardInterrupt

    stopped.on_episode = interrupt
    with pytest.raises(KeyboardInterrupt):
        stopped.run()
    assert stopped.saved_iteration == 2
    assert load_checkpoint(tmp_path / "resumed" / "checkpoints" / "latest.pt")["iteration"] == 2
    kept = read_metrics(tmp_path / "resumed")
    assert [r["iteration"] for r in kept] == [1, 2] and not _eval_figures(kept[1])  # the check's figures: not yet

    pool_runs.clear()
    again = Trainer(cfg, tmp_path / "resumed", resume=True)
    again.run(stop_after_iterations=1)
    # The undone check of iteration 2 joined iteration 3's collection, as in the uninterrupted run.
    assert pool_runs[0] == [EVAL_FN] * 2 + [ROLLOUT_FN] * 2
    resumed = read_metrics(tmp_path / "resumed")

    def deterministic(rows):
        return [{k: v for k, v in r.items() if not k.startswith("time/")} for r in rows]

    assert deterministic(resumed) == deterministic(straight)
    assert [list(r) for r in resumed] == [list(r) for r in straight]  # the same keys, in the same order
    a = load_checkpoint(tmp_path / "straight" / "checkpoints" / "latest.pt")["learner"]
    b = load_checkpoint(tmp_path / "resumed" / "checkpoints" / "latest.pt")["learner"]
    for part in ("actor", "critic"):
        for key, value in a[part].items():
            assert torch.equal(value, b[part][key]), (part, key)
    # TensorBoard: every line's scalars at its agent steps, the checks' among them, once each, in
    # both runs (the resumed one keeps the checkpointed iteration's and adds its check's).
    for run in ("straight", "resumed"):
        events = EventAccumulator(str(tmp_path / run / "tb"))
        events.Reload()
        assert [e.step for e in events.Scalars("rollout/success")] == [r["agent_steps"] for r in straight], run
        assert [(e.step, e.value) for e in events.Scalars("eval/av_trips")] == \
            [(r["agent_steps"], r["eval/av_trips"]) for r in straight if "eval/av_trips" in r], run


def test_a_check_plays_under_the_standard_reward_whatever_the_run_trains_with(small, tmp_path, monkeypatch):
    """A run trained with other reward weights (a tuned collision weight) is scored on the scenario's
    standard reward: its check's episodes are played under the preset's weights, so the return of a
    crash is the standard penalty, by hand, not the trained one."""
    cfg = _config(small, overrides={**small, "reward.collision": 80.0, "reward.accel": 0.5})
    trainer = Trainer(cfg, tmp_path / "run")
    try:
        tasks = trainer._check_tasks(train_mod._weights_blob(trainer.learner))
    finally:
        trainer.close()
    standard = env_config_for("3lane").reward
    assert trainer.env_config.reward.collision == 80.0 and standard.collision == 20.0
    assert train_mod.standard_reward(cfg) == standard
    assert [from_dict(EnvConfig, t.args["env"]) for t in tasks] == \
        [dataclasses.replace(trainer.env_config, reward=standard)] * cfg.eval_episodes

    def play(policy, config, *, episodes, seed, **_kw):
        """One AV at the limit for two decisions, crashing in the second, paid by the env's reward."""
        v = config.scenario.speed_limit_mps
        paid = [reward_terms(config.reward, speed_mps=v, speed_limit_mps=v, accel_mps2=0.0, jerk_mps3=0.0,
                             collided=crash, arrived=False) for crash in (False, True)]
        trip = Trip("av_0", "collided", (v, v), (0.0, 0.0), collision_cause="rear-end",
                    return_terms={k: sum(p[k] for p in paid) for k in REWARD_TERMS})
        return [EpisodeResult(seed, 0, [trip])]

    monkeypatch.setattr(train_mod, "run_episodes", play)
    threads = torch.get_num_threads()
    try:
        episodes = [ep for t in tasks for ep in train_mod.eval_job(t.args, 0, 0)]
    finally:
        torch.set_num_threads(threads)  # the worker function sets one thread
    figures = train_mod.held_out_figures(episodes)
    # efficiency 1.0 * (v / v_lim)^2 = 1 per decision, twice; the standard collision penalty 20 (trained: 80)
    assert figures["eval/Return_efficiency"] == 2.0 and figures["eval/Return_collision"] == -20.0
    assert figures["eval/Return"] == -18.0 and figures["eval/Return_accel"] == 0.0
    assert figures["eval/R_success"] == 0.0 and figures["eval/av_trips"] == cfg.eval_episodes
