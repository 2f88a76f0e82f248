"""The experiments' settings: one frozen dataclass per command, importable without torch, numpy or SUMO.

The command line derives its options from these fields (:mod:`uamp.cli.options`) when
it starts, so this module imports only light ones; the modules that do the work
(:mod:`uamp.experiments.train`, :mod:`~uamp.experiments.evaluate`, ...) import their
settings from here and re-export them. A check that needs the method table (the
registry, built from the policies and networks, so torch) imports it when a
setting is checked, not when this module is imported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uamp.algos.ppo_config import PPOConfig
from uamp.config import PREDICTOR_HIDDEN, SEED_ALLOWED, ConfigError, EnvConfig, check_seed, is_integer, is_seed
from uamp.experiments.workers import HANG_TIMEOUT_S
from uamp.scenarios import DEFAULT_PRESET, PRESETS, env_config_for

EVAL_SEED_BASE = 2**31
"""evaluation traffic seeds are EVAL_SEED_BASE + k; training seeds are below it"""


def _method_table() -> Any:
    """:mod:`uamp.algos.registry`, imported when a method name is checked: it is built from the
    policies and networks (torch), which the command line does not import to start."""
    import uamp.algos.registry as registry  # heavy (torch): only once a setting names a method

    return registry


def _learning_variants() -> dict[str, Any]:
    """The learning methods' :class:`~uamp.algos.variants.Variant` by name (imported as above)."""
    from uamp.algos.variants import VARIANTS  # heavy (torch): only once a setting names a method

    return VARIANTS


# -- uamp eval ------------------------------------------------------------------------------

@dataclass(frozen=True)
class EvalConfig:
    """An evaluation: methods on one scenario, ``episodes`` episodes per traffic seed."""

    methods: tuple[str, ...] = field(default=(), metadata={"cli": "--method", "cli_short": "-m"})
    """method names; repeat the option or comma-separate"""
    scenario: str = field(default=DEFAULT_PRESET, metadata={"cli": "--scenario", "cli_short": "-s"})
    """scenario preset: 2lane, 3lane or 4lane"""
    episodes: int = 20
    """episodes per traffic seed"""
    seeds: tuple[int, ...] = field(default=(0,), metadata={"cli": "--seed"})
    """traffic seed(s) (each a sequence of episodes); repeat for several"""

    def __post_init__(self) -> None:
        methods = tuple(m.strip() for item in self.methods for m in str(item).split(",") if m.strip())
        object.__setattr__(self, "methods", methods)
        if not methods:
            raise ConfigError("methods", self.methods, "at least one method name")
        twice = sorted({m for m in methods if methods.count(m) > 1})
        if twice:  # results are by method: the second would silently replace the first
            raise ConfigError("methods", twice[0], "given twice; each method once")
        if not (isinstance(self.episodes, int) and not isinstance(self.episodes, bool) and self.episodes >= 1):
            raise ConfigError("episodes", self.episodes, "at least 1")
        if not self.seeds or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in self.seeds):
            raise ConfigError("seeds", self.seeds, "one or more integer seeds >= 0")


# -- uamp train -----------------------------------------------------------------------------

@dataclass(frozen=True)
class TrainConfig:
    """One training run."""

    method: str = field(default="rmappo", metadata={"cli_short": "-m"})
    """learning method: ippo, rmappo, pdrl, mappo-pis, uamp, uamp-no-intent, uamp-no-ucvl"""
    scenario: str = field(default=DEFAULT_PRESET, metadata={"cli_short": "-s"})
    """scenario preset: 2lane, 3lane or 4lane"""
    overrides: dict[str, Any] = field(default_factory=dict)
    """scenario / env overrides on top of the preset"""
    total_steps: int = field(default=200_000, metadata={"cli": "--steps"})
    """training budget in agent decisions (one AV, one decision); with --resume, the run's own unless given"""
    episodes_per_iteration: int = 8
    """episodes collected per PPO iteration, split over the workers"""
    workers: int = 1
    """rollout worker processes, one SUMO each"""
    seed: int = 0
    """root seed of the run"""
    eval_every: int = 10
    """evaluate on held-out traffic every this many iterations (0: only at the end)"""
    eval_episodes: int = 4
    """held-out episodes per evaluation"""
    until_flat: bool = False
    """stop once the held-out curve has flattened (docs/design.md, "Budgets that converge"), the
    steps being a cap"""
    hang_timeout_s: float = HANG_TIMEOUT_S
    """a worker silent this long is considered hung and restarted [s]"""
    predictor: str | None = None
    """start the intent predictor from this file (`uamp intent train`), else from scratch;
    either way it is trained online unless ppo.predictor_epochs is 0"""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO hyper-parameters"""

    def __post_init__(self) -> None:
        def integer(x: object) -> bool:
            return isinstance(x, int) and not isinstance(x, bool)

        checks = (("total_steps", integer(self.total_steps) and self.total_steps >= 1, "an integer >= 1"),
                  ("episodes_per_iteration", integer(self.episodes_per_iteration) and self.episodes_per_iteration >= 1,
                   "an integer >= 1"),
                  ("workers", integer(self.workers) and 1 <= self.workers <= 64, "an integer from 1 to 64"),
                  ("seed", integer(self.seed) and 0 <= self.seed < EVAL_SEED_BASE,
                   f"an integer from 0 to {EVAL_SEED_BASE - 1}"),
                  ("eval_every", integer(self.eval_every) and self.eval_every >= 0, "an integer >= 0 (0: only at the end)"),
                  ("eval_episodes", integer(self.eval_episodes) and self.eval_episodes >= 1, "an integer >= 1"),
                  ("until_flat", isinstance(self.until_flat, bool) and (not self.until_flat or self.eval_every >= 1),
                   "True or False; True needs held-out checks during training (eval_every >= 1)"),
                  ("hang_timeout_s", isinstance(self.hang_timeout_s, (int, float)) and not isinstance(
                      self.hang_timeout_s, bool) and self.hang_timeout_s > 0,
                   "a positive duration in s"))
        for name, ok, allowed in checks:
            if not ok:
                raise ConfigError(name, getattr(self, name), allowed)
        _method_table().check_method(self.method)  # last: the table imports torch
        variants = _learning_variants()
        if self.predictor is not None and not (self.learned and variants[self.method].uses_predictor):
            raise ConfigError("predictor", self.predictor,
                              f"only for methods with an intent predictor "
                              f"({', '.join(m for m, v in variants.items() if v.uses_predictor)})")

    @property
    def learned(self) -> bool:
        """the method learns (a rule-based one only names the scenario of a grid cell)"""
        return self.method in _learning_variants()

    def env_config(self) -> EnvConfig:
        return env_config_for(self.scenario, self.overrides)


# -- uamp grid ------------------------------------------------------------------------------

@dataclass(frozen=True)
class BackendSettings:
    """Where a grid's cells run."""

    workers: int = 2
    """rollout workers per training run"""
    cells_at_once: int = 1
    """cells the local backend runs at once, each in its own process (Ray fits as many as the CPUs
    allow); on 2 cores two cells of 1 worker each do more than one cell of 2 workers"""
    backend: str = "local"
    """local (worker processes) or ray"""
    address: str | None = None
    """Ray cluster address (default: start a local Ray)"""

    def __post_init__(self) -> None:
        if self.backend not in ("local", "ray"):
            raise ConfigError("backend", self.backend, "local or ray")
        if not (is_integer(self.workers) and 1 <= self.workers <= 64):
            raise ConfigError("workers", self.workers, "1 to 64")
        if not (is_integer(self.cells_at_once) and 1 <= self.cells_at_once <= 64):
            raise ConfigError("cells_at_once", self.cells_at_once, "1 to 64")
        if self.cells_at_once > 1 and self.backend != "local":
            raise ConfigError("cells_at_once", self.cells_at_once, "1 with --backend ray (Ray fits the cells to the CPUs)")
        if self.address is not None and self.backend != "ray":
            raise ConfigError("address", self.address, "only with --backend ray")


# -- uamp bench -----------------------------------------------------------------------------

def _at_least_one(settings: Any, *names: str) -> None:
    for name in names:
        value = getattr(settings, name)
        if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
            raise ConfigError(name, value, "an integer >= 1")


@dataclass(frozen=True)
class EnvBench:
    """``uamp bench env``: the env beside bare libsumo."""

    scenario: str = field(default=DEFAULT_PRESET, metadata={"cli_short": "-s"})
    """scenario preset: 2lane, 3lane or 4lane"""
    episodes: int = 3
    """episodes per repeat"""
    repeats: int = 3
    """alternating repeats; the best of each side is reported"""
    seed: int = 0
    """traffic seed of the first episode"""
    phases: bool = False
    """also time each phase of the env's reset and step (CPU time per decision, over the same episodes)"""

    def __post_init__(self) -> None:
        _at_least_one(self, "episodes", "repeats")
        check_seed("seed", self.seed)


@dataclass(frozen=True)
class TrainBench:
    """``uamp bench train``: training speed with 1 and 2 rollout workers."""

    method: str = field(default=TrainConfig.method, metadata={"cli_short": "-m"})
    """learning method"""
    scenario: str = field(default=DEFAULT_PRESET, metadata={"cli_short": "-s"})
    """scenario preset: 2lane, 3lane or 4lane"""
    iterations: int = 8
    """timed PPO iterations per worker count (each a whole iteration: collection, batch, update)"""
    episodes_per_iteration: int = TrainConfig.episodes_per_iteration
    """episodes per iteration"""
    seed: int = 0
    """root seed of the timed runs, and traffic seed of the first bare-libsumo episode"""
    bare_episodes: int = EnvBench.episodes
    """episodes of bare libsumo per repeat, the yardstick of the training efficiency (as `uamp bench env`)"""
    bare_repeats: int = EnvBench.repeats
    """alternating repeats of those episodes (env, then bare libsumo); the best is reported"""

    def __post_init__(self) -> None:
        _at_least_one(self, "iterations", "episodes_per_iteration", "bare_episodes", "bare_repeats")
        check_seed("seed", self.seed)


@dataclass(frozen=True)
class InferBench:
    """``uamp bench infer``: UAMP's inference per decision beside simulating it."""

    scenario: str = field(default=DEFAULT_PRESET, metadata={"cli_short": "-s"})
    """scenario preset: 2lane, 3lane or 4lane"""
    num_avs: int = 20
    """AVs in the scenario"""
    length_m: float = 2000.0
    """road length [m]; 2000 puts all 20 AVs on the road at once"""
    episodes: int = 2
    """episodes to record decisions from"""
    seed: int = 0
    """traffic seed of the recorded episodes"""
    repeats: int = 20
    """timed repeats of each recorded decision"""

    def __post_init__(self) -> None:
        _at_least_one(self, "episodes", "repeats", "num_avs")
        check_seed("seed", self.seed)
        self.env_config()  # the preset, the length and the AV count are checked here, before any episode

    def env_config(self) -> EnvConfig:
        return env_config_for(self.scenario, {"length_m": self.length_m, "num_avs": self.num_avs})


LEARN_STUDY = "bench-learn"
"""the study whose grid ``uamp bench learn`` runs (``uamp/experiments/studies/bench-learn.yaml``)"""
LEARN_PROFILE = "bench"
"""the study's own profile: the benchmark's seeds, budget and held-out episodes"""


def _items(value: Any, name: str, allowed: str) -> tuple[str, ...]:
    """The names of a repeatable option, each item possibly comma-separated."""
    items = tuple(x.strip() for item in (value if isinstance(value, (tuple, list)) else (value,))
                  for x in str(item).split(",") if x.strip())
    if not items:
        raise ConfigError(name, value, allowed)
    for x in items:
        if items.count(x) > 1:
            raise ConfigError(name, x, f"given twice; {allowed}")
    return items


@dataclass(frozen=True)
class LearnBench:
    """``uamp bench learn``: learned methods beside the reference policies on the calibrated layouts.

    The layouts, methods, seeds, budget and held-out episodes not given are the ``bench-learn``
    study's (its ``bench`` profile), filled in when the settings are built: the study is read
    with the method table, which the command line does not import to start."""

    layouts: tuple[str, ...] | None = None
    """layouts (calibrated presets) to run: 2lane, 3lane, 4lane; repeat the option or comma-separate
    (default: the bench-learn study's, all three)"""
    methods: tuple[str, ...] | None = field(default=None, metadata={"cli_short": "-m"})
    """learned methods to train, beside keep, max-speed, safe-follow and mvcm; repeat the option or
    comma-separate (default: the bench-learn study's)"""
    seeds: tuple[int, ...] | None = field(default=None, metadata={"cli_type": tuple[str, ...]})
    """training seeds of every learned method; repeat the option or comma-separate (default: the
    bench-learn study's bench profile's)"""
    steps: int | None = None
    """training budget of every learned cell in agent decisions (default: the bench-learn study's bench
    profile's)"""
    workers: int = 2
    """rollout worker processes of each training run"""
    cells_at_once: int = 1
    """cells run at once, each in its own process (``uamp grid run --cells-at-once``)"""
    eval_episodes: int | None = None
    """held-out episodes of every cell, the same traffic for every method of a layout (default: the
    bench-learn study's bench profile's)"""
    store: Path = field(default=Path("results/bench-learn-store"), metadata={"output": "folder"})
    """results store of the benchmark's cells (cells/, cells.csv, episodes.csv): a second run resumes it"""

    def __post_init__(self) -> None:
        from uamp.experiments.studies import study  # heavy (the method table, torch): the study's defaults

        st = study(LEARN_STUDY)
        profile = st.profile(LEARN_PROFILE)
        rule_based = _method_table().RULE_BASED_METHODS
        layouts_known = tuple(label for label, _, _ in st.conditions)
        defaults = {"layouts": layouts_known, "methods": tuple(m for m in st.methods if m not in rule_based),
                    "seeds": profile.seeds, "steps": profile.steps, "eval_episodes": profile.eval_episodes}
        for name, value in defaults.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        layouts_allowed = f"one or more of {', '.join(layouts_known)}"
        layouts = _items(self.layouts, "layouts", layouts_allowed)
        for x in layouts:
            if x not in layouts_known:
                raise ConfigError("layouts", x, layouts_allowed)
        object.__setattr__(self, "layouts", tuple(x for x in layouts_known if x in layouts))  # the study's order
        learned = _method_table().LEARNED_METHODS
        allowed = f"one or more learned methods: {', '.join(learned)}"
        methods = _items(self.methods, "methods", allowed)
        for x in methods:
            if x not in learned:
                more = " (the references are always run)" if x in rule_based else ""
                raise ConfigError("methods", x, allowed + more)
        object.__setattr__(self, "methods", methods)
        seeds_allowed = f"one or more distinct integers from 0 to {EVAL_SEED_BASE - 1}"
        seeds = []
        for x in _items(self.seeds, "seeds", seeds_allowed):
            try:
                seed = int(x)
            except ValueError:
                raise ConfigError("seeds", x, seeds_allowed) from None
            if not 0 <= seed < EVAL_SEED_BASE:
                raise ConfigError("seeds", seed, seeds_allowed)
            seeds.append(seed)
        if len(set(seeds)) != len(seeds):
            raise ConfigError("seeds", self.seeds, seeds_allowed)
        object.__setattr__(self, "seeds", tuple(seeds))
        _at_least_one(self, "steps", "eval_episodes")
        BackendSettings(workers=self.workers, cells_at_once=self.cells_at_once)  # the grid's own checks
        object.__setattr__(self, "store", Path(self.store))


# -- uamp intent ----------------------------------------------------------------------------

class IntentDataError(ValueError):
    """A dataset or an experiment setting that cannot be used, and why."""


RECORD_POLICY = "mvcm"
"""the rule-based policy that drives the AVs while HDV intents are recorded"""


@dataclass(frozen=True)
class IntentTrainConfig:
    """Supervised training of the intent predictor (truncated BPTT, Adam)."""

    epochs: int = 30
    """passes over the dataset's ego sequences"""
    seed: int = 0
    """root seed: network initialisation (seed, 1) and sequence order (seed, 2, epoch)"""
    hidden: int = PREDICTOR_HIDDEN
    """LSTM and attention width H"""
    lr: float = PPOConfig.predictor_lr
    """Adam learning rate (the one the online training of UAMP uses too)"""
    chunk_steps: int = 20
    """truncated BPTT: gradient through at most this many decisions; the state is carried on, detached"""
    batch_sequences: int = 32
    """ego sequences unrolled side by side per update"""
    grad_clip: float = 1.0
    """gradient norm clip"""

    def __post_init__(self) -> None:
        for name in ("epochs", "hidden", "chunk_steps", "batch_sequences"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise IntentDataError(f"invalid {name}={value!r}: an integer >= 1")
        for name in ("lr", "grad_clip"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                    and value > 0):
                raise IntentDataError(f"invalid {name}={value!r}: a positive number")
        if not is_seed(self.seed):
            raise IntentDataError(f"invalid seed={self.seed!r}: {SEED_ALLOWED}")


# -- uamp calibrate -------------------------------------------------------------------------

CALIBRATED_PRESETS: tuple[str, ...] = ("2lane", "3lane", "4lane")
"""the presets of the paper's main table"""


@dataclass(frozen=True)
class CalibrationConfig:
    """What ``uamp calibrate`` runs: MVCM on each preset, ``episodes`` episodes of traffic seed ``seed``."""

    presets: tuple[str, ...] = field(default=CALIBRATED_PRESETS, metadata={"cli": "--preset"})
    """presets to run; repeat the option (default: the paper's 2lane, 3lane, 4lane)"""
    episodes: int = 20
    """episodes per preset (the paper's tables: 20)"""
    seed: int = 0
    """traffic seed of the episode sequence, as `uamp eval --seed`"""

    def __post_init__(self) -> None:
        presets = tuple(p.strip() for item in self.presets for p in str(item).split(",") if p.strip())
        object.__setattr__(self, "presets", presets)
        if not presets or any(p not in PRESETS for p in presets):
            raise ConfigError("presets", self.presets, f"one or more of {', '.join(PRESETS)}")
        if not (isinstance(self.episodes, int) and not isinstance(self.episodes, bool) and self.episodes >= 1):
            raise ConfigError("episodes", self.episodes, "an integer >= 1")
        if not (isinstance(self.seed, int) and not isinstance(self.seed, bool) and self.seed >= 0):
            raise ConfigError("seed", self.seed, "an integer >= 0")


# -- uamp tune ------------------------------------------------------------------------------

TUNE_SEED_BASE = 10_000
"""the training seeds of a trial are TUNE_SEED_BASE + i: none of the studies' (0-4), so a recipe is
never chosen on a training run that a benchmark cell repeats; the held-out checks are played on
traffic EVAL_SEED_BASE + k, apart from the grids' evaluation traffic (2**31 + 10**6 and up)"""


@dataclass(frozen=True)
class TuneConfig:
    """One hyper-parameter search (``uamp tune``)."""

    out: Path = field(metadata={"cli_short": "-o", "output": "folder"})
    """folder of the search: its study (tune.db), the trials' runs and tables; its parent must exist"""
    method: str = field(default="rmappo", metadata={"cli_short": "-m"})
    """learning method to tune: ippo, rmappo, pdrl, mappo-pis, uamp, uamp-no-intent, uamp-no-ucvl"""
    scenario: str = field(default=DEFAULT_PRESET, metadata={"cli_short": "-s"})
    """scenario preset: 2lane, 3lane or 4lane"""
    overrides: dict[str, Any] = field(default_factory=dict)
    """scenario / env overrides on top of the preset, for every trial (no reward weights: the
    objective's reward is the preset's)"""
    trials: int = 40
    """trials of the search, finished or pruned, over all its sessions (a resumed search runs the rest)"""
    timeout_s: float | None = field(default=None, metadata={"cli": "--timeout"})
    """wall time of this session [s]: no trial starts after it (the running one finishes); none: no limit"""
    total_steps: int = field(default=100_000, metadata={"cli": "--steps"})
    """training budget of every trial and training seed, in agent decisions"""
    train_seeds: int = 1
    """training runs per trial, seeds 10000, 10001, ...; the trial's value is their mean"""
    seed: int = 0
    """seed of the TPE sampler: the same seed proposes the same first trials"""
    workers: int = 1
    """rollout worker processes of each training, one SUMO each"""
    eval_every: int = 5
    """a held-out check every this many PPO iterations (and at the end of the budget)"""
    eval_episodes: int = 8
    """held-out episodes per check (traffic seeds 2**31 + k, apart from the grids' evaluation)"""
    last_checks: int = 3
    """a seed's score is its mean held-out return over this many last checks (the final one included)"""
    startup_trials: int = 10
    """trials TPE draws at random before it models the space; none is pruned before this many completed"""
    warmup_share: float = 0.25
    """no pruning before a training seed has run this share of its budget"""
    report_points: int = 20
    """points of the common grid of agent steps at which a trial reports its score for pruning"""

    def __post_init__(self) -> None:
        variants = _learning_variants()
        if self.method not in variants:  # an unknown name, or a rule-based method (nothing to tune)
            raise ConfigError("method", self.method, f"a learning method to tune: one of {', '.join(variants)}")
        positive = (("trials", self.trials), ("total_steps", self.total_steps), ("train_seeds", self.train_seeds),
                    ("eval_every", self.eval_every), ("eval_episodes", self.eval_episodes),
                    ("last_checks", self.last_checks), ("report_points", self.report_points))
        for name, value in positive:
            if not (is_integer(value) and value >= 1):
                raise ConfigError(name, value, "an integer >= 1")
        if not (is_integer(self.startup_trials) and self.startup_trials >= 0):
            raise ConfigError("startup_trials", self.startup_trials, "an integer >= 0")
        if not (is_integer(self.seed) and 0 <= self.seed < 2**32):
            raise ConfigError("seed", self.seed, f"an integer from 0 to {2**32 - 1}")
        if self.timeout_s is not None and not (isinstance(self.timeout_s, (int, float)) and not isinstance(
                self.timeout_s, bool) and math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ConfigError("timeout_s", self.timeout_s, "a positive duration in s, or none")
        if not (isinstance(self.warmup_share, (int, float)) and not isinstance(self.warmup_share, bool)
                and 0 <= self.warmup_share < 1):
            raise ConfigError("warmup_share", self.warmup_share, "a share of the budget, from 0 to below 1")
        rewards = [k for k in self.overrides if k == "reward" or str(k).startswith("reward.")]
        if rewards:
            raise ConfigError(rewards[0], self.overrides[rewards[0]],
                              "no reward weight: a search is scored on the preset's reward (the collision "
                              "weight a trial trains with is a dimension of the search space)")
        out = Path(self.out)
        if out.exists() and not out.is_dir():
            raise ConfigError("out", str(out), "a folder (this is a file)")
        if not out.parent.is_dir():
            raise ConfigError("out", str(out), f"a folder whose parent exists ({out.parent} does not): create "
                                               f"it first")
        self.base_train()  # the scenario and the trial settings are checked now, before anything is written

    def base_train(self) -> TrainConfig:
        """A trial's training settings before its sampled ones (seed: the first training seed)."""
        config = TrainConfig(method=self.method, scenario=self.scenario, overrides=dict(self.overrides),
                             total_steps=self.total_steps, workers=self.workers, seed=TUNE_SEED_BASE,
                             eval_every=self.eval_every, eval_episodes=self.eval_episodes)
        config.env_config()
        return config

    def train_seeds_list(self) -> list[int]:
        return [TUNE_SEED_BASE + i for i in range(self.train_seeds)]
