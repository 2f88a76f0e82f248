"""The PPO loop end to end: critic inputs, determinism, resume, worker crashes, checkpoints, run folder."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import threading
import time

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from uamp.algos.checkpoint import CheckpointError, learner_from_checkpoint, load_checkpoint, save_checkpoint
from uamp.algos.ppo import PPOConfig, PPOLearner
from uamp.algos.rollout import run_episode
from uamp.algos.variants import VARIANTS
from uamp.cli import app
from uamp.config import build_env_config, to_dict
from uamp.env import HighwayEnv
from uamp.env import features as F
from uamp.algos.rule_based import REFERENCES
from uamp.experiments.train import EVAL_SEED_BASE, TrainConfig, Trainer, read_metrics, rollout_job, train_seed
from uamp.primitives import ACTIONS
from uamp.scenarios import load_preset

SMALL_PPO = PPOConfig(hidden=(32, 32), epochs=2, minibatches=2, chunk_len=5)


def _train_config(small, **kw) -> TrainConfig:
    base = dict(method="rmappo", overrides=dict(small), total_steps=100_000, workers=1, episodes_per_iteration=2,
                eval_every=2, eval_episodes=1, ppo=SMALL_PPO, seed=3)
    base.update(kw)
    return TrainConfig(**base)


def _deterministic(rows):
    return [{k: v for k, v in r.items() if not k.startswith("time/")} for r in rows]


class RecordingEnv(HighwayEnv):
    """Remembers every global state it handed out."""

    def state(self):
        s = super().state()
        self.states.append(s.copy())
        return s


@pytest.mark.parametrize("method", ["ippo", "rmappo"])
def test_centralised_critic_receives_state_and_decentralised_one_does_not(small, method):
    cfg = build_env_config(None, {**load_preset("3lane"), **small})
    env = RecordingEnv(cfg)
    env.states = []
    sc = cfg.scenario
    obs_dim, state_dim = F.obs_dim(cfg.max_neighbors, cfg.lateral_obs), F.state_dim(sc.num_avs, sc.lanes, sc.length_m)
    learner = PPOLearner(VARIANTS[method], obs_dim, state_dim, 5, SMALL_PPO)
    try:
        rollout = run_episode(env, learner, seed=1, rng=np.random.default_rng(0))
    finally:
        env.close()
    steps = sum(tr.length for tr in rollout.trajectories)
    assert steps == rollout.agent_steps > 20
    for tr in rollout.trajectories:
        if method == "rmappo":
            assert tr.critic_in.shape == (tr.length, state_dim + obs_dim)
            np.testing.assert_array_equal(tr.critic_in[:, state_dim:], tr.obs)
            recorded = {s.tobytes() for s in env.states}
            assert all(row[:state_dim].tobytes() in recorded for row in tr.critic_in)
            assert tr.actor_h.shape[1] == 32  # GRU state carried
        else:
            assert tr.critic_in.shape == (tr.length, obs_dim + 1)
            np.testing.assert_array_equal(tr.critic_in[:, :obs_dim], tr.obs)
            # the last input is the AV's progress along the road: it only grows, within [0, 1]
            assert (np.diff(tr.critic_in[:, obs_dim]) >= 0).all() and 0.0 <= tr.critic_in[-1, obs_dim] <= 1.0
            assert tr.actor_h.shape[1] == 0
    if method == "ippo":
        assert env.states == []  # the decentralised critic never asks for the global state


def test_two_runs_with_the_same_seed_and_one_worker_are_identical(small, tmp_path):
    rows, weights = [], []
    for name in ("a", "b"):
        trainer = Trainer(_train_config(small), tmp_path / name)
        trainer.run(stop_after_iterations=2)
        rows.append(_deterministic(read_metrics(tmp_path / name)))
        weights.append(trainer.learner.actor.state_dict())
    assert len(rows[0]) == 2 and rows[0] == rows[1]
    assert "eval/R_success" in rows[0][1]
    for key in weights[0]:
        assert torch.equal(weights[0][key], weights[1][key])
    other = Trainer(_train_config(small, seed=4), tmp_path / "c")
    other.run(stop_after_iterations=1)
    assert _deterministic(read_metrics(tmp_path / "c"))[0] != rows[0][0]


def test_a_stopped_and_resumed_run_ends_identical_to_an_uninterrupted_one(small, tmp_path):
    straight = Trainer(_train_config(small), tmp_path / "straight")
    straight.run(stop_after_iterations=3)
    first = Trainer(_train_config(small), tmp_path / "resumed")
    first.run(stop_after_iterations=1)
    # A stale line past the checkpoint (as a crash between log and checkpoint would leave) is dropped.
    with open(tmp_path / "resumed" / "metrics.jsonl", "a") as fh:
        fh.write(json.dumps({"iteration": 2, "stale": True}) + "\n")
    again = Trainer(_train_config(small), tmp_path / "resumed", resume=True)
    assert again.iteration == 1
    again.run(stop_after_iterations=2)
    assert _deterministic(read_metrics(tmp_path / "resumed")) == _deterministic(read_metrics(tmp_path / "straight"))
    a = load_checkpoint(tmp_path / "straight" / "checkpoints" / "latest.pt")
    b = load_checkpoint(tmp_path / "resumed" / "checkpoints" / "latest.pt")
    assert a["iteration"] == b["iteration"] == 3 and a["agent_steps"] == b["agent_steps"]
    for part in ("actor", "critic"):
        for key, value in a["learner"][part].items():
            assert torch.equal(value, b["learner"][part][key])
    assert a["learner"]["optimizer"]["state"].keys() == b["learner"]["optimizer"]["state"].keys()


def slow_rollout_job(args, attempt, skip):
    """rollout_job, but the first try of episode 1 dawdles before it starts, so that the
    test's SIGKILL reliably lands in the middle of that episode."""
    if args["worker"] == 1 and attempt == 0:
        time.sleep(2.0)
    yield from rollout_job(args, attempt, skip)


def test_a_worker_killed_mid_rollout_does_not_stop_training_nor_leak_its_episode(small, tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(os.path.dirname(__file__))  # spawned workers import this module
    cfg = _train_config(small, episodes_per_iteration=3, eval_every=0)
    trainer = Trainer(cfg, tmp_path / "run")
    trainer.rollout_fn = f"{__name__}:slow_rollout_job"
    killed = []

    def kill_once(pool, episode) -> None:
        if not killed:  # episode 0 arrived; kill the worker once it is into episode 1
            pid = pool.pids[0]
            killed.append(pid)
            threading.Timer(0.5, os.kill, (pid, signal.SIGKILL)).start()

    trainer.on_episode = kill_once
    trainer.run(stop_after_iterations=1)
    row = read_metrics(tmp_path / "run")[0]
    assert killed and row["workers/restarts"] == 1 and row["workers/dropped_episodes"] == 1
    assert row["rollout/episodes"] == 3
    seeds = trainer.last_episode_seeds
    # Episode 0 was delivered; episode 1 died with the worker (attempt 0) and is absent: the
    # restarted worker replayed it with new traffic (attempt 1); episode 2 ran as planned.
    assert seeds == [train_seed(3, 0, 0, 0, 0), train_seed(3, 0, 1, 1, 0), train_seed(3, 0, 2, 0, 0)]
    assert train_seed(3, 0, 1, 0, 0) not in seeds
    trainer.on_episode = None
    trainer.run(stop_after_iterations=1)  # training goes on
    assert trainer.iteration == 2
    assert read_metrics(tmp_path / "run")[1]["workers/restarts"] == 0  # counted per iteration


def test_corrupted_or_mismatched_checkpoints_are_refused(small, tmp_path):
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="corrupted or not a uamp checkpoint"):
        load_checkpoint(garbage)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")
    cfg = build_env_config(None, {**load_preset("3lane"), **small})
    sc = cfg.scenario
    dims = (F.obs_dim(cfg.max_neighbors, cfg.lateral_obs), F.state_dim(sc.num_avs, sc.lanes, sc.length_m), 5)
    good = save_checkpoint(tmp_path / "ippo.pt", PPOLearner(VARIANTS["ippo"], *dims, SMALL_PPO), method="ippo",
                           env_config=to_dict(cfg), iteration=1, agent_steps=10)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[:200])
    with pytest.raises(CheckpointError, match="corrupted"):
        load_checkpoint(truncated)
    payload = load_checkpoint(good)
    with pytest.raises(CheckpointError, match="trained with method 'ippo', not 'rmappo'"):
        learner_from_checkpoint(payload, method="rmappo")
    with pytest.raises(CheckpointError, match="observations of size"):
        learner_from_checkpoint(payload, method="ippo", obs_dim=dims[0] + 7)
    # the same width but other vehicles in each slot: refused too (a wave-1 checkpoint was nearest-first)
    with pytest.raises(CheckpointError, match="neighbor_order='roles', but this scenario has 'nearest'"):
        learner_from_checkpoint(payload, neighbor_order="nearest")
    legacy = {**payload, "env_config": {k: v for k, v in payload["env_config"].items() if k != "neighbor_order"}}
    with pytest.raises(CheckpointError, match="neighbor_order='nearest', but this scenario has 'roles'"):
        learner_from_checkpoint(legacy, neighbor_order="roles")
    runner = CliRunner()
    result = runner.invoke(app, ["eval", "-m", "ippo", "--checkpoint", str(garbage), "--length-m", "300"])
    assert result.exit_code == 2 and "corrupted" in result.output and "Traceback" not in result.output
    # A decentralised critic does not see the global state: a checkpoint fits another lane count.
    result = runner.invoke(app, ["eval", "-m", "ippo", "--checkpoint", str(good), "--episodes", "1",
                                 "--length-m", "300", "--num-avs", "3", "--lanes", "2"])
    assert result.exit_code == 0, result.output
    central = save_checkpoint(tmp_path / "rmappo.pt", PPOLearner(VARIANTS["rmappo"], *dims, SMALL_PPO),
                              method="rmappo", env_config=to_dict(cfg), iteration=1, agent_steps=10)
    with pytest.raises(CheckpointError, match="global state of size"):
        learner_from_checkpoint(load_checkpoint(central), method="rmappo", state_dim=dims[1] + 1)
    result = runner.invoke(app, ["eval", "-m", "rmappo", "--checkpoint", str(central), "--length-m", "300",
                                 "--num-avs", "3", "--lanes", "2"])
    assert result.exit_code == 2 and "global state of size" in result.output


def test_run_folder_config_tensorboard_and_eval_through_the_cli(small, tmp_path):
    trainer = Trainer(_train_config(small, total_steps=1), tmp_path / "run")
    last = trainer.run()  # a budget of 1 step: one iteration, then the final evaluation
    assert trainer.iteration == 1 and "eval/R_success" in last
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["train"]["method"] == "rmappo" and config["env"]["scenario"]["num_avs"] == 3
    for pkg in ("uamp", "eclipse-sumo", "torch", "git"):
        assert pkg in config["versions"]
    rows = read_metrics(tmp_path / "run")
    assert len(rows) == 1 and rows[0]["eval/av_trips"] == 3
    for key in ("rollout/success", "rollout/V_avg", "rollout/J_acc", "train/policy_loss", "train/value_loss",
                "train/entropy", "train/approx_kl", "train/clip_fraction", "time/steps_per_s"):
        assert key in rows[0], key
    # the held-out evaluation's actions and the degenerate flag, computed in the worker processes
    histogram = [rows[0][f"eval/actions/{a}"] for a in ACTIONS]
    match = {r: rows[0][f"eval/match/{r}"] for r in REFERENCES}
    assert sum(histogram) >= rows[0]["eval/av_trips"] and all(0.0 <= v <= 1.0 for v in match.values())
    best = max(match, key=match.get)
    assert rows[0]["eval/degenerate"] == (best if match[best] >= 0.9 else None)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path / "run" / "tb"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"rollout/success", "train/entropy", "time/steps_per_s", "eval/R_success", "eval/match/max-speed",
            "eval/actions/accelerate"} <= tags
    final = tmp_path / "run" / "checkpoints" / "final.pt"
    out = tmp_path / "e.json"
    overrides = [f"--{k.replace('_', '-')}={v}" for k, v in small.items() if k in ("length_m", "num_avs")]
    result = CliRunner().invoke(app, ["eval", "-m", "rmappo", "--checkpoint", str(final), "--episodes", "1",
                                      *overrides, "--json", str(out)])
    # The CLI has no warm-up/window options: the checkpoint's state size must still match.
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["av_trips"] == 3 and 0.0 <= data["R_success"] <= 1.0
    assert set(data["collision_causes"]) == {"rear-end", "struck-from-behind", "own-lane-change", "cut-in"}
    best = max(data["reference_match"], key=data["reference_match"].get)
    assert data["degenerate"] == (best if data["reference_match"][best] >= 0.9 else None)  # a learned method
    # Evaluation traffic seeds (EVAL_SEED_BASE + k) are disjoint from every training seed.
    train_seeds = {train_seed(s, it, j, a, 0) for s in range(3) for it in range(20) for j in range(8) for a in range(2)}
    assert max(train_seeds) < EVAL_SEED_BASE and len(train_seeds) == 3 * 20 * 8 * 2


def test_the_run_settings_are_tensorboard_hparams_beside_its_scalars(small, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import api_pb2, plugin_data_pb2

    ppo = dataclasses.replace(SMALL_PPO, lr=7e-4)
    Trainer(_train_config(small, total_steps=1, episodes_per_iteration=1, eval_episodes=1, ppo=ppo),
            tmp_path / "run").run()
    events = EventAccumulator(str(tmp_path / "run" / "tb"))  # the run's own folder, not a sub-run
    events.Reload()
    content = {tag.split("/")[-1]: plugin_data_pb2.HParamsPluginData.FromString(data)
               for tag, data in events.PluginTagToContent("hparams").items()}
    assert set(content) == {"experiment", "session_start_info", "session_end_info"}
    hp = content["session_start_info"].session_start_info.hparams
    assert hp["method"].string_value == "rmappo" and hp["scenario"].string_value == "3lane"
    assert hp["seed"].number_value == 3 and hp["total_steps"].number_value == 1
    assert hp["ppo.lr"].number_value == pytest.approx(7e-4) and hp["ppo.hidden"].string_value == "[32, 32]"
    # the resolved scenario: the test's override and the preset's value
    assert hp["env.scenario.length_m"].number_value == small["length_m"] and hp["env.scenario.lanes"].number_value == 3
    metrics = {m.name.tag for m in content["experiment"].experiment.metric_infos}
    assert {"eval/R_success", "eval/J_acc", "rollout/success"} <= metrics <= set(events.Tags()["scalars"])
    assert content["session_end_info"].session_end_info.status == api_pb2.STATUS_SUCCESS


def test_the_train_summary_prints_the_held_out_actions_and_the_flag(small, tmp_path):
    args = ["train", "-m", "ippo", "--steps", "1", "--episodes-per-iteration", "1", "--eval-episodes", "1",
            "--hidden", "16", "--hidden", "16", "--run-dir", str(tmp_path / "run"),
            *(f"--{k.replace('_', '-')}={v}" for k, v in small.items())]
    result = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    row = read_metrics(tmp_path / "run")[-1]
    line = next(text for text in result.output.splitlines() if text.startswith("held-out actions:"))
    for a in ACTIONS:
        assert f"{a} {row[f'eval/actions/{a}']}" in line
    flag = row["eval/degenerate"]
    assert (f"degenerate (acts as {flag})" if flag else "not degenerate") in result.output
    assert f"{row['eval/match/max-speed']:.2f} (max-speed)" in result.output


def _predictor_state(trainer):
    return {k: v.clone() for k, v in trainer.learner.predictor.state_dict().items()}


def test_uamp_trains_its_predictor_online_and_logs_the_uncertainty(small, tmp_path):
    trainer = Trainer(_train_config(small, method="uamp"), tmp_path / "u")
    initial = _predictor_state(trainer)
    trainer.run(stop_after_iterations=2)
    rows = read_metrics(tmp_path / "u")
    for key in ("ucvl/eps_mean", "ucvl/eps_p90", "ucvl/gap_mean", "ucvl/support_mean", "intent/accuracy",
                "intent/nll", "intent/train_loss", "time/predictor_s"):
        assert key in rows[0], key
    assert 0.0 < rows[0]["ucvl/eps_mean"] <= 1.0 and rows[0]["ucvl/gap_mean"] >= 0.0
    assert rows[0]["intent/labels"] > 50 and 0.0 <= rows[1]["intent/accuracy"] <= 1.0
    after = trainer.learner.predictor.state_dict()
    assert any(not torch.equal(initial[k], after[k]) for k in initial)
    # ppo.predictor_epochs = 0: the predictor stays as it started
    frozen = Trainer(_train_config(small, method="uamp", ppo=dataclasses.replace(SMALL_PPO, predictor_epochs=0)),
                     tmp_path / "f")
    start = _predictor_state(frozen)
    frozen.run(stop_after_iterations=1)
    assert all(torch.equal(start[k], v) for k, v in frozen.learner.predictor.state_dict().items())
    assert "intent/train_loss" not in read_metrics(tmp_path / "f")[0]


def test_a_resumed_uamp_run_ends_identical_including_its_predictor(small, tmp_path):
    cfg = _train_config(small, method="uamp", eval_every=0)
    straight = Trainer(cfg, tmp_path / "s")
    straight.run(stop_after_iterations=2)
    Trainer(cfg, tmp_path / "r").run(stop_after_iterations=1)
    again = Trainer(cfg, tmp_path / "r", resume=True)
    again.run(stop_after_iterations=1)
    assert _deterministic(read_metrics(tmp_path / "r")) == _deterministic(read_metrics(tmp_path / "s"))
    a = load_checkpoint(tmp_path / "s" / "checkpoints" / "latest.pt")["learner"]
    b = load_checkpoint(tmp_path / "r" / "checkpoints" / "latest.pt")["learner"]
    for part in ("actor", "critic", "predictor"):
        for key, value in a[part].items():
            assert torch.equal(value, b[part][key]), (part, key)


def test_a_warm_start_predictor_must_fit_the_scenario(small, tmp_path):
    from uamp.config import ConfigError
    from uamp.models.intent import PredictorConfig, save_predictor

    env_cfg = build_env_config(None, {**load_preset("3lane"), **small})
    good = PredictorConfig.for_env(env_cfg)
    torch.manual_seed(9)
    model = good.build()
    save_predictor(tmp_path / "good.pt", model, good)
    save_predictor(tmp_path / "two_lanes.pt", model, dataclasses.replace(good, lanes=2))
    with pytest.raises(ConfigError, match="differs in lanes \\(file 2, run 3\\)"):
        Trainer(_train_config(small, method="uamp", predictor=str(tmp_path / "two_lanes.pt")), tmp_path / "a")
    with pytest.raises(ConfigError, match="only for methods with an intent predictor"):
        _train_config(small, method="ippo", predictor=str(tmp_path / "good.pt"))
    trainer = Trainer(_train_config(small, method="uamp", predictor=str(tmp_path / "good.pt")), tmp_path / "b")
    for key, value in model.state_dict().items():
        assert torch.equal(value, trainer.learner.predictor.state_dict()[key])


@pytest.mark.parametrize("method", ["uamp", "mappo-pis"])
def test_predictor_methods_evaluate_from_their_checkpoint_through_the_cli(small, tmp_path, method):
    trainer = Trainer(_train_config(small, method=method, total_steps=1), tmp_path / "run")
    trainer.run()
    out = tmp_path / "e.json"
    overrides = [f"--{k.replace('_', '-')}={v}" for k, v in small.items() if k in ("length_m", "num_avs")]
    result = CliRunner().invoke(app, ["eval", "-m", method, "--checkpoint", str(tmp_path / "run" / "checkpoints" /
                                      "final.pt"), "--episodes", "1", *overrides, "--json", str(out)])
    assert result.exit_code == 0, result.output
    assert json.loads(out.read_text())["av_trips"] == 3


def test_resuming_a_finished_run_changes_nothing(small, tmp_path):
    trainer = Trainer(_train_config(small, total_steps=1, method="ippo"), tmp_path / "run")
    trainer.run()
    before = (tmp_path / "run" / "metrics.jsonl").read_text()
    weights = {k: v.clone() for k, v in trainer.learner.actor.state_dict().items()}
    again = Trainer.resume_run(tmp_path / "run")
    again.run()
    assert (tmp_path / "run" / "metrics.jsonl").read_text() == before
    assert again.iteration == trainer.iteration == 1
    assert all(torch.equal(v, again.learner.actor.state_dict()[k]) for k, v in weights.items())
    assert (tmp_path / "run" / "checkpoints" / "final.pt").is_file()


def _tb_scalars(run_dir) -> dict[str, list[tuple[int, float]]]:
    """Every TensorBoard scalar of a run as TensorBoard shows it (purges applied): tag -> [(step, value)]."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tb"))
    events.Reload()
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]}


def test_resuming_or_extending_a_finished_run_loses_no_tensorboard_point(small, tmp_path):
    """A finished run's last iteration and final evaluation are logged at its checkpoint's agent
    steps: a resume keeps them (TensorBoard hides only what lies after the checkpoint), and so does
    a resume with a larger budget, which adds its own points after them."""
    run = tmp_path / "run"
    Trainer(_train_config(small, total_steps=1, method="ippo"), run).run()
    before = _tb_scalars(run)
    steps = read_metrics(run)[-1]["agent_steps"]
    assert before["eval/R_success"] == [(steps, pytest.approx(read_metrics(run)[-1]["eval/R_success"]))]
    Trainer.resume_run(run).run()
    assert _tb_scalars(run) == before
    Trainer.resume_run(run, total_steps=steps + 1).run()  # one more iteration and its final evaluation
    extended = _tb_scalars(run)
    for tag, points in before.items():
        assert extended[tag][:len(points)] == points, tag
    rows = read_metrics(run)
    assert [s for s, _ in extended["rollout/success"]] == [r["agent_steps"] for r in rows]
    assert [s for s, _ in extended["eval/R_success"]] == [r["agent_steps"] for r in rows]


def test_a_run_stopped_during_its_final_evaluation_evaluates_on_resume(small, tmp_path):
    trainer = Trainer(_train_config(small, total_steps=1, method="ippo"), tmp_path / "run")
    trainer.run()
    path = tmp_path / "run" / "metrics.jsonl"
    full = path.read_text()
    row = json.loads(full.splitlines()[-1])
    stripped = {k: v for k, v in row.items() if not k.startswith("eval/")}
    path.write_text("".join(line + "\n" for line in full.splitlines()[:-1]) + json.dumps(stripped) + "\n")
    Trainer.resume_run(tmp_path / "run").run()
    rows = read_metrics(tmp_path / "run")
    assert len(rows) == 1 and rows[0]["iteration"] == 1
    assert {k: v for k, v in rows[0].items() if k.startswith("eval/")} == \
        {k: v for k, v in row.items() if k.startswith("eval/")}


def test_a_worker_loads_each_iterations_weights_once_and_a_new_blob_always(small, monkeypatch):
    from uamp.experiments import train as train_mod

    cfg = build_env_config(None, {**load_preset("3lane"), **small})
    source = PPOLearner.for_env(VARIANTS["ippo"], cfg, SMALL_PPO)
    dims = [source.obs_dim, source.state_dim, source.n_actions, source.predictor_features]
    args = {"env": to_dict(cfg), "variant": "ippo", "ppo": to_dict(SMALL_PPO), "dims": dims,
            "weights": train_mod._weights_blob(source)}
    monkeypatch.setattr(train_mod, "_CACHE", {})
    loads = []
    real_loads = train_mod.pickle.loads
    monkeypatch.setattr(train_mod.pickle, "loads", lambda b: (loads.append(1), real_loads(b))[1])
    try:
        env, learner = train_mod._worker_env_and_learner(args)
        train_mod._worker_env_and_learner(dict(args))  # the same iteration's next task: no second load
        assert len(loads) == 1
        for name, p in learner.actor.state_dict().items():
            assert torch.equal(p, source.actor.state_dict()[name])
        with torch.no_grad():
            source.actor.head.bias.add_(1.0)  # the next iteration's weights
        train_mod._worker_env_and_learner({**args, "weights": train_mod._weights_blob(source)})
        assert len(loads) == 2
        assert torch.equal(learner.actor.head.bias, source.actor.head.bias)
        # other PPO settings make a new learner in the worker: it loads the blob, even an unchanged one
        other = {**args, "weights": train_mod._weights_blob(source), "ppo": to_dict(dataclasses.replace(SMALL_PPO, lr=1e-3))}
        _, fresh = train_mod._worker_env_and_learner(other)
        assert fresh is not learner and len(loads) == 3
        assert torch.equal(fresh.actor.head.bias, source.actor.head.bias)
    finally:
        train_mod._CACHE.get("env") and train_mod._CACHE["env"].close()
