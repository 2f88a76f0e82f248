"""The Python API: train and evaluate from a script or a notebook, as the command line does.

:func:`train` is ``uamp train`` and :func:`evaluate` is ``uamp eval``: the same
settings under the same names (the fields of :class:`~uamp.experiments.train.TrainConfig`,
:class:`~uamp.algos.ppo.PPOConfig`, :class:`~uamp.experiments.evaluate.EvalConfig` and the
scenario's), the same code path, so the same seed gives the same numbers. Both are
exported from the package (``uamp.train``, ``uamp.evaluate``)::

    import uamp

    run = uamp.train("ippo", "3lane", total_steps=50_000, seed=1, workers=2, ppo={"lr": 3e-4})
    print(run.metrics["eval/R_success"], run.checkpoint)
    table = uamp.evaluate(["ippo", "mvcm"], "3lane", episodes=20, checkpoint=run.checkpoint)
    print(table["ippo"]["R_success"], table["mvcm"]["R_success"])

In a script file, call them under ``if __name__ == "__main__":``: the rollout workers are
spawned and import the main script again (an unguarded script is stopped at once, with that
advice). Bad input raises :class:`uamp.config.ConfigError` (or a :class:`uamp.algos.registry.MethodError`)
naming the setting and what is allowed, before any SUMO starts.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from uamp.algos.ppo import PPOConfig
from uamp.algos.registry import RULE_BASED_METHODS, check_method, make_policy
from uamp.config import ConfigError, from_dict
from uamp.experiments.evaluate import EvalConfig, evaluate_policies
from uamp.experiments.train import TrainConfig, Trainer, default_run_dir
from uamp.scenarios import DEFAULT_PRESET, env_config_for


@dataclass(frozen=True)
class TrainResult:
    """What a finished training run left behind."""

    run_dir: Path
    """the run folder: config.json, metrics.jsonl, tb/, checkpoints/"""
    checkpoint: Path
    """the final policy (``checkpoints/final.pt``), for :func:`evaluate` or ``uamp eval --checkpoint``"""
    metrics: dict[str, Any]
    """the last ``metrics.jsonl`` row: the final held-out evaluation (``eval/R_success``, ``eval/V_avg``,
    ...) and the last iteration's ``rollout/``, ``train/`` and ``time/`` figures"""
    config: TrainConfig
    """the resolved settings of the run"""


def train(method: str = TrainConfig.method, scenario: str = DEFAULT_PRESET, *, run_dir: str | Path | None = None,
          overrides: Mapping[str, Any] | None = None, ppo: PPOConfig | Mapping[str, Any] | None = None,
          progress: Callable[[dict[str, Any]], None] | None = None, **settings: Any) -> TrainResult:
    """Train a learning method with PPO until its budget is spent, then evaluate it on held-out
    traffic: ``uamp train`` from Python.

    ``settings`` are the other :class:`~uamp.experiments.train.TrainConfig` fields by name
    (``total_steps``, ``seed``, ``workers``, ``episodes_per_iteration``, ``eval_every``,
    ``eval_episodes``, ``hang_timeout_s``, ``predictor``); ``ppo`` the PPO settings (a
    :class:`~uamp.algos.ppo.PPOConfig` or a dict of its fields); ``overrides`` scenario or env
    fields on top of the preset (``density_vph``, ``num_avs``, ``length_m``, ``reward.<term>``,
    ...). The run goes to ``run_dir`` (default ``runs/METHOD-SCENARIO-sSEED``), which must not
    hold a run yet; ``progress(row)`` is called with each iteration's metrics row."""
    data = {"method": method, "scenario": scenario, "overrides": dict(overrides or {}), **settings}
    if ppo is not None:
        data["ppo"] = ppo  # a dict becomes a PPOConfig, its unknown names refused as ``ppo.NAME``
    config = from_dict(TrainConfig, data)
    config.env_config()  # validate the scenario before anything starts
    folder = Path(run_dir) if run_dir is not None else default_run_dir(config)
    trainer = Trainer(config, folder)
    last = trainer.run(progress=progress)
    return TrainResult(folder, folder / "checkpoints" / "final.pt", last, trainer.config)


def evaluate(methods: str | Sequence[str], scenario: str = DEFAULT_PRESET, *,
             episodes: int = EvalConfig.episodes, seeds: int | Sequence[int] = EvalConfig.seeds,
             checkpoint: str | Path | None = None, overrides: Mapping[str, Any] | None = None
             ) -> dict[str, dict[str, Any]]:
    """Run methods for ``episodes`` episodes of each traffic seed and measure them: ``uamp eval``
    from Python. Returns, per method, what ``uamp eval --json`` writes under ``methods``: the
    paper's metrics pooled over every trip (``V_avg``, ``T_travel``, ``J_acc``, ``R_success``) and
    the return per AV trip (``Return``, and each reward term's share ``Return_<term>``), their mean
    and 95% interval over seeds (``ci95_over_seeds``, the return's too), exits, collision causes,
    the action histogram, the reference matches and the ``degenerate`` flag.

    ``methods``: names (rule-based or learned, comma-separated or a list); a learned one needs
    ``checkpoint`` (one learned method per call). ``overrides``: scenario or env fields on top of
    the preset, as for :func:`train` (a checkpoint's own scenario settings are not applied)."""
    names = (methods,) if isinstance(methods, str) else tuple(methods)
    ev = EvalConfig(methods=names, scenario=scenario, episodes=episodes,
                    seeds=(seeds,) if isinstance(seeds, int) else tuple(seeds))
    for m in ev.methods:
        check_method(m)
    config = env_config_for(ev.scenario, overrides)
    learned = [m for m in ev.methods if m not in RULE_BASED_METHODS]
    if checkpoint is not None and len(learned) > 1:
        raise ConfigError("checkpoint", str(checkpoint), f"one learned method to load it into, not {len(learned)} "
                                                         f"({', '.join(learned)}): evaluate them one at a time")
    policies = {m: make_policy(m, config, Path(checkpoint) if m in learned and checkpoint is not None else None)
                for m in ev.methods}
    return evaluate_policies(policies, config, episodes=ev.episodes, seeds=ev.seeds)


__all__ = ["TrainResult", "evaluate", "train"]
