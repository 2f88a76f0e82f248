"""The hyper-parameter search (uamp/experiments/tune.py): a killed search resumes without repeating
its finished trials, every trial is scored on the standard reward whatever collision weight it
trained with, TPE with the same seed proposes the same trials, pruning stops a bad trial, and a
search refuses to resume with other settings. The search machinery runs on a fake training that
writes metrics rows at once; one real training checks that a pruned run stops cleanly and resumes."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import optuna
import pytest
import torch
from optuna.trial import TrialState

from uamp.algos.ppo import PPOConfig
from uamp.env.rewards import reward_terms
from uamp.experiments import train as train_mod
from uamp.experiments import tune
from uamp.experiments.evaluate import EpisodeResult
from uamp.experiments.train import TrainConfig, Trainer, read_metrics
from uamp.metrics import REWARD_TERMS, Trip

ROOT = Path(__file__).resolve().parents[2]

FAKE = textwrap.dedent('''
    import math
    from pathlib import Path

    def curve(config):
        """A trial's held-out return: best at lr 5e-4, lower with a high collision weight."""
        return -abs(math.log10(config.ppo.lr / 5e-4)) - config.overrides.get("reward.collision", 20.0) / 100

    def fake_train(config, run_dir, on_row, quality=None, jitter=0):
        """Metrics rows as a Trainer writes them: an iteration of 100 (+ jitter) agent steps per
        episode, a held-out check every eval_every iterations and at the end, rising to the trial's
        value."""
        Path(run_dir).mkdir(parents=True, exist_ok=True)
        value = curve(config) if quality is None else quality
        rows, steps, it = [], 0, 0
        while steps < config.total_steps:
            it += 1
            steps += (100 + jitter) * config.episodes_per_iteration
            row = {"iteration": it, "agent_steps": steps}
            if it % config.eval_every == 0 or steps >= config.total_steps:
                row.update({"eval/Return": value * min(steps / config.total_steps, 1.0), "eval/R_success": 0.9,
                            "eval/V_avg": 10.0, "eval/J_acc": 0.5, "eval/T_travel": 30.0})
            rows.append(row)
            on_row(row)
        return rows
''')
fake: dict = {}
exec(FAKE, fake)


def _config(out: Path, **kw) -> tune.TuneConfig:
    base = dict(out=out, trials=4, total_steps=4000, startup_trials=2, eval_every=2, last_checks=2)
    base.update(kw)
    return tune.TuneConfig(**base)


class Recorder:
    """A fake training that records every call (its config and run folder)."""

    def __init__(self, quality=None):
        self.calls: list[tuple[TrainConfig, Path]] = []
        self.quality = quality
        self.rows: list[int] = []

    def __call__(self, config, run_dir, on_row):
        self.calls.append((config, Path(run_dir)))
        emitted = []

        def counted(row):
            emitted.append(row)
            on_row(row)

        try:
            # episodes of other lengths in every training: its checks fall at agent steps of their own
            return fake["fake_train"](config, run_dir, counted,
                                      None if self.quality is None else self.quality(len(self.calls) - 1),
                                      jitter=3 * len(self.calls))
        finally:
            self.rows.append(len(emitted))


def _study(out: Path) -> optuna.Study:
    return optuna.load_study(study_name=tune.STUDY_NAME, storage=f"sqlite:///{out / tune.DB_NAME}")


def test_a_search_killed_mid_trial_resumes_without_repeating_finished_trials(tmp_path):
    out = tmp_path / "search"
    script = tmp_path / "search.py"
    script.write_text(FAKE + textwrap.dedent(f'''
        import sys, time
        from uamp.experiments import tune

        calls = []

        def train(config, run_dir, on_row):
            calls.append(run_dir)
            if len(calls) == 2:  # the second trial: killed in the middle of its training
                fake_train(config, run_dir, lambda row: on_row(row) if row["iteration"] <= 2 else None)
                Path({str(tmp_path)!r}, "killme").write_text(str(run_dir))
                time.sleep(600)
            return fake_train(config, run_dir, on_row)

        tune.run_search(tune.TuneConfig(out=Path({str(out)!r}), trials=4, total_steps=4000, startup_trials=2,
                                        eval_every=2, last_checks=2), train=train)
    '''))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, str(script)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (tmp_path / "killme").exists() and proc.poll() is None:
            time.sleep(0.1)
        assert (tmp_path / "killme").exists(), proc.communicate()[1]
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    killed_run = Path((tmp_path / "killme").read_text())
    before = {t.number: t for t in _study(out).get_trials()}
    assert [(n, t.state) for n, t in before.items()] == [(0, TrialState.COMPLETE), (1, TrialState.RUNNING)]
    assert before[1].intermediate_values  # it had reported checks before it was killed

    again = Recorder()
    result = tune.run_search(_config(out), train=again)
    trials = {t.number: t for t in _study(out).get_trials()}
    # The finished trial is kept as it was and never trained again; the killed one is failed and
    # runs again with its settings, in its own run folder (a real training resumes there).
    assert trials[0].params == before[0].params and trials[0].value == before[0].value
    assert (out / "runs" / tune.run_key(again.calls[0][0])) == again.calls[0][1] == killed_run
    assert out / trials[0].user_attrs["runs"][0] not in [run_dir for _, run_dir in again.calls]
    assert trials[1].state == TrialState.FAIL and trials[1].user_attrs["killed"] is True
    assert trials[2].params == before[1].params and trials[2].user_attrs["retry_of"] == 1
    # The count is the search's: 4 finished trials in all, 3 of them run in this session.
    finished = [t for t in trials.values() if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]
    assert len(finished) == 4 and len(again.calls) == 3 and result.ran == 3
    assert sorted(trials) == [0, 1, 2, 3, 4]
    # A third session has nothing left to do, and trains nothing.
    third = Recorder()
    assert tune.run_search(_config(out), train=third).ran == 0 and third.calls == []
    table = (out / "tune.md").read_text()
    assert "4 of 4 trials finished" in table and "| 1 | killed |" in table


def _crash_episode(policy, config, *, episodes, seed, **_kw):
    """One AV at the limit for two decisions, crashing in the second, paid by the env's reward."""
    v = config.scenario.speed_limit_mps
    paid = [reward_terms(config.reward, speed_mps=v, speed_limit_mps=v, accel_mps2=0.0, jerk_mps3=0.0,
                         collided=crash, arrived=False) for crash in (False, True)]
    trip = Trip("av_0", "collided", (v, v), (0.0, 0.0), collision_cause="rear-end",
                return_terms={k: sum(p[k] for p in paid) for k in REWARD_TERMS})
    return [EpisodeResult(seed, 0, [trip])]


def test_the_objective_scores_with_the_standard_weights_whatever_collision_weight_it_trained_with(
        tmp_path, monkeypatch):
    """Each trial trains with its own collision weight (from 5 to 80); its checks are the trainer's own,
    played on a synthetic episode paid by the env they are given: the value is the standard
    reward's, by hand 2 x 1.0 (efficiency at the limit) - 20 (collision) = -18, never -3 or -78."""
    monkeypatch.setattr(train_mod, "run_episodes", _crash_episode)
    trained: list[float] = []

    def train(config, run_dir, on_row):
        trainer = Trainer(config, run_dir)  # the trial's real settings and check tasks; nothing is played
        try:
            trained.append(trainer.env_config.reward.collision)
            tasks = trainer._check_tasks(train_mod._weights_blob(trainer.learner))
        finally:
            trainer.close()
        threads = torch.get_num_threads()
        try:
            episodes = [ep for t in tasks for ep in train_mod.eval_job(t.args, 0, 0)]
        finally:
            torch.set_num_threads(threads)
        row = {"iteration": 1, "agent_steps": config.total_steps, **train_mod.held_out_figures(episodes)}
        on_row(row)
        return [row]

    space = {"reward.collision": tune.Float(5.0, 80.0), "ppo.hidden": tune.Choice(((8,),))}
    cfg = _config(tmp_path / "search", trials=3, startup_trials=3, eval_episodes=2, last_checks=1)
    result = tune.run_search(cfg, space=space, train=train)
    assert trained == [t.params["reward.collision"] for t in result.trials] and len(set(trained)) == 3
    assert all(w != 20.0 for w in trained)  # none trained with the standard weight
    assert [t.value for t in result.trials] == [-18.0] * 3
    assert all(t.user_attrs["figures"]["R_success"] == 0.0 for t in result.trials)


def test_a_trials_value_is_the_mean_of_its_last_checks_over_its_seeds():
    checks = [{"eval/Return": r, "eval/R_success": s, "eval/V_avg": 10.0, "eval/J_acc": 1.0, "eval/T_travel": t}
              for r, s, t in ((0.0, 0.0, None), (4.0, 0.5, 30.0), (6.0, 1.0, 20.0), (8.0, 1.0, None))]
    a = tune.seed_score(checks, 3)
    assert a["Return"] == 6.0 and a["R_success"] == pytest.approx(2.5 / 3) and a["T_travel"] == 25.0
    b = tune.seed_score(checks[:1], 3)  # fewer checks than asked: all of them
    assert b["Return"] == 0.0 and math.isnan(b["T_travel"])
    both = tune.trial_figures([a, b])
    assert both["Return"] == 3.0 and both["T_travel"] == 25.0


def test_tpe_with_the_same_seed_proposes_the_same_first_trials(tmp_path):
    def proposals(name: str, seed: int, trials: int = 4) -> list[dict]:
        result = tune.run_search(_config(tmp_path / name, trials=trials, startup_trials=2, seed=seed),
                                 train=Recorder())
        return [t.params for t in result.trials]

    first = proposals("a", 0)
    assert len(first) == 4 and len({t["ppo.lr"] for t in first}) == 4
    assert proposals("b", 0) == first  # the random start and TPE's own proposals after it
    assert proposals("c", 1, trials=1)[0] != first[0]


def test_pruning_stops_a_trial_whose_intermediate_values_are_bad(tmp_path):
    """Trials 0 and 1 learn, trial 2 does not: pruned past the warm-up, its training stopped before
    its budget; trials whose checks fall at other agent steps (episodes per iteration 4 or 16)
    still report at the same steps, so the median pruner compares them."""
    recorder = Recorder(quality=lambda i: -5.0 if i == 2 else 1.0 + i)
    space = {"ppo.lr": tune.Float(1e-4, 1e-3, log=True), "episodes_per_iteration": tune.Choice((4, 16))}
    cfg = _config(tmp_path / "search", trials=4, startup_trials=2, eval_every=1, warmup_share=0.25,
                  report_points=10)
    result = tune.run_search(cfg, space=space, train=recorder)
    states = [t.state for t in result.trials]
    assert states == [TrialState.COMPLETE, TrialState.COMPLETE, TrialState.PRUNED, TrialState.COMPLETE]
    grid = [cfg.total_steps * k // 10 for k in range(1, 11)]
    assert {p["episodes_per_iteration"] for p in (t.params for t in result.trials)} == {4, 16}
    for t in result.trials[:2] + result.trials[3:]:
        assert sorted(t.intermediate_values) == grid, t.params
    pruned = result.trials[2]
    full = math.ceil(cfg.total_steps / (109 * pruned.params["episodes_per_iteration"]))
    assert recorder.rows[2] < full  # its training was stopped
    assert pruned.user_attrs["pruned_at"]["agent_steps"] >= cfg.warmup_share * cfg.total_steps
    assert max(pruned.intermediate_values) < cfg.total_steps
    assert "| 2 | pruned |" in (cfg.out / "tune.md").read_text()


def test_a_search_refuses_to_resume_with_other_settings_naming_what_differs(tmp_path):
    out = tmp_path / "search"
    tune.run_search(_config(out, trials=2), train=Recorder())
    for change, named in (({"total_steps": 5000}, "total_steps (stored 4000, now 5000)"),
                          ({"trials": 3}, "trials (stored 2, now 3)"),
                          ({"method": "ippo"}, 'method (stored "rmappo", now "ippo")'),
                          ({"train_seeds": 2}, "train_seeds")):
        with pytest.raises(tune.TuneError, match=named.replace("(", r"\(").replace(")", r"\)")):
            tune.run_search(_config(out, **{"trials": 2, **change}), train=Recorder())
    with pytest.raises(tune.TuneError, match=r"space \(ppo.lr\)"):
        tune.run_search(_config(out, trials=2), space={**tune.SEARCH_SPACE, "ppo.lr": tune.Float(1e-5, 1e-3)},
                        train=Recorder())
    # where it runs and for how long may change: nothing left to do
    assert tune.run_search(_config(out, trials=2, workers=2, timeout_s=60.0), train=Recorder()).ran == 0


def test_the_search_space_names_settings_a_trial_can_take(tmp_path):
    base = _config(tmp_path / "x").base_train()
    tune.check_space(base, tune.SEARCH_SPACE)
    config = tune.apply_params(base, {"ppo.lr": 1e-3, "episodes_per_iteration": 16, "reward.collision": 50.0,
                                      "ppo.hidden": (64, 64)})
    assert config.ppo == PPOConfig(lr=1e-3, hidden=(64, 64)) and config.episodes_per_iteration == 16
    assert config.env_config().reward.collision == 50.0
    for name, dim, text in (("total_steps", tune.Int(1, 2), "budget"), ("ppo.nope", tune.Float(0.1, 0.2), "PPO field"),
                            ("nope", tune.Choice((1,)), "not a setting"), ("ppo.gamma", tune.Float(0.9, 1.5),
                                                                           "ppo.gamma")):
        with pytest.raises(tune.ConfigError, match=text):
            tune.check_space(base, {name: dim})


def test_a_pruned_training_stops_cleanly_and_resumes_from_its_checkpoint(small, tmp_path):
    """A real training: the pruning decision (an exception from the row callback) stops it with its
    last checkpoint and releases its folder; run again, it replays the rows it has and resumes."""
    config = TrainConfig(method="ippo", overrides=dict(small), total_steps=300, episodes_per_iteration=2,
                         eval_every=1, eval_episodes=1, seed=tune.TUNE_SEED_BASE,
                         ppo=PPOConfig(hidden=(16,), epochs=1, minibatches=1, chunk_len=5))
    run = tmp_path / "run"
    seen: list[dict] = []

    def stop(row):
        seen.append(row)
        if "eval/Return" in row:
            raise optuna.TrialPruned("bad")

    with pytest.raises(optuna.TrialPruned):
        tune.train_or_resume(config, run, stop)
    checked = [r["iteration"] for r in seen if "eval/Return" in r]
    assert checked == [1] and (run / "checkpoints" / "latest.pt").exists()
    assert not (run / "checkpoints" / "final.pt").exists()
    again: list[dict] = []
    rows = tune.train_or_resume(config, run, again.append)  # the folder's lock was released
    assert (run / "checkpoints" / "final.pt").exists() and rows == read_metrics(run)
    assert again[0]["iteration"] == 1 and again[0]["eval/Return"] == seen[0]["eval/Return"]
    assert rows[-1]["agent_steps"] >= config.total_steps and "eval/Return" in rows[-1]
    assert [r["iteration"] for r in again if "eval/Return" in r] == [r["iteration"] for r in rows if "eval/Return" in r]
