"""Studies as data: the YAML files that say which cells a grid runs, read and checked here.

A study is conditions (a scenario preset and overrides: the column groups of its
table) x methods (the rows) x the training seeds of a budget profile. The
paper's studies are files in ``uamp/experiments/studies/`` (``main.yaml``,
``density.yaml``, ...) beside ``profiles.yaml``, the budgets every study runs at
(smoke, demo, paper). A user's study is a file of the same form anywhere::

    name: my-study
    title: MVCM and UAMP on a short 3-lane road
    conditions:
      - {label: short, preset: 3lane, overrides: {length_m: 300.0, num_avs: 3},
         seeds: {paper: [0, 1, 2, 3, 4]},   # optional: this condition's training seeds at a profile
         steps: {paper: 600000}}            # optional: this condition's training budget at a profile
    methods: [mvcm, uamp]
    steps: {paper: 300000}          # optional: another training budget at a profile
    eval_seed: {paper: 2149483648}  # optional: another held-out traffic seed at a profile
    variants:                       # optional: a row that is a method with other PPO settings
      uamp-literal: {method: uamp, ppo: {ucvl_target: literal}, name: UAMP (literal target)}
    curve: {paper: {every: 20, episodes: 20}}   # optional: held-out checks during training at a profile
                                    # (default every 10 iterations on 4 episodes)
    ppo: {ucvl_samples: 32}         # optional: PPO settings of every row (a variant's own win)
    profiles:                       # optional: budgets of the study's own, beside smoke/demo/paper
      quick: {steps: 5000, seeds: [0, 1], eval_episodes: 4, episodes_per_iteration: 2}
      # a profile may also fix eval_seed: the held-out traffic seed (default the grid's, 2**31 + 2e6)

and runs with ``uamp grid run my-study.yaml --profile smoke``. A file is checked
in two steps, both before anything runs, each error one line naming the file and
the field (:class:`StudyError`): :func:`load_study` checks its form, names and
each condition's scenario on its preset; :func:`check_study` checks it at the
chosen profile (the scenarios with the profile's road settings, the PPO
settings, conditions and rows that the report could not tell apart).

:mod:`uamp.experiments.grid` runs the :class:`Cell` s a study makes and never
imports this module.
"""

from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml

from uamp.algos.registry import METHODS, PAPER_NAMES, RULE_BASED_METHODS, MethodError, check_method
from uamp.algos.ppo import PPOConfig
from uamp.config import ConfigError, build_env_config, from_dict, to_dict
from uamp.experiments.grid import GRID_EVAL_SEED, Cell
from uamp.experiments.train import EVAL_SEED_BASE, TrainConfig
from uamp.scenarios import PRESETS, env_config_for

CALIBRATED_STUDIES: tuple[str, ...] = ("main", "ablation", "density", "penetration", "styles", "demo", "ucvl",
                                       "ucvl-target")
"""the studies on the presets at the paper's operating point, in the paper's order (its five, then ours)"""
BENCHMARK_STUDIES: tuple[str, ...] = ("bench-learn",)
"""studies that a benchmark command runs (``uamp bench learn``), each with a profile of its own"""
CHECK_STUDIES: tuple[str, ...] = ("ucvl-check", "ucvl-horizon", "ucvl-centred", "budget-2lane")
"""studies of our own that put one claim to a test"""
BUILTIN_STUDIES: tuple[str, ...] = (*CALIBRATED_STUDIES, *(f"{name}-freeflow" for name in CALIBRATED_STUDIES),
                                    *BENCHMARK_STUDIES, *CHECK_STUDIES)
"""the studies in ``uamp/experiments/studies/``: the calibrated ones, then the same on wave 1's free-flow
traffic (whose cells are in the committed stores), then the benchmarks' and the checks'"""

STUDY_FIELDS = ("name", "title", "conditions", "methods", "steps", "eval_seed", "variants", "profiles", "paper_table",
                "curve", "ppo")
CURVE_FIELDS = ("every", "episodes")
DEFAULT_CURVE: tuple[int, int] = (TrainConfig.eval_every, TrainConfig.eval_episodes)
"""(every, episodes) of a cell's held-out checks during training unless its study's ``curve`` says otherwise"""
PAPER_TABLES = ("main", "density", "styles")
"""the paper's printed tables a study can be shown beside (Table 1, Table 2, Table 3)"""
CONDITION_FIELDS = ("label", "preset", "overrides", "seeds", "steps")
VARIANT_FIELDS = ("method", "ppo", "name")
PROFILE_FIELDS = ("steps", "seeds", "eval_episodes", "episodes_per_iteration", "overrides", "ppo", "eval_seed",
                  "until_flat")
MAX_SEED = 2**31 - 1
"""training seeds stay below 2**31, so that they never meet the evaluation's traffic seed"""
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


class StudyError(ConfigError):
    """A study that cannot run. The one-line message starts with the study's file, then names the
    field (``conditions[1].overrides.num_avs``), then what is wrong."""

    def __init__(self, source: str, field_name: str, problem: str, value: Any = None) -> None:
        self.source, self.field_name, self.value, self.allowed = source, field_name, value, problem
        ValueError.__init__(self, ": ".join(part for part in (source, field_name, problem) if part))

    @classmethod
    def invalid(cls, source: str, field_name: str, value: Any, allowed: str) -> StudyError:
        """``SOURCE: invalid FIELD=VALUE: ALLOWED``, the :class:`ConfigError` form."""
        err = cls(source, "", f"invalid {field_name}={value!r}: {allowed}", value)
        err.field_name, err.allowed = field_name, allowed
        return err


@dataclass(frozen=True)
class Profile:
    """Budgets of one grid size."""

    name: str
    steps: int
    """training budget of a learned cell [agent decisions]"""
    seeds: tuple[int, ...]
    """training seeds of a learned method (a rule-based one has one cell, seed 0)"""
    eval_episodes: int
    episodes_per_iteration: int
    overrides: dict[str, Any] = field(default_factory=dict)
    """road settings applied to every cell (smoke: a short road, few AVs)"""
    ppo: dict[str, Any] = field(default_factory=dict)
    """PPOConfig overrides of every learned cell"""
    eval_seed: int = GRID_EVAL_SEED
    """traffic seed of every cell's held-out evaluation (the grid's, unless the profile fixes another)"""
    until_flat: bool = False
    """a learned cell trains until its held-out curve has flattened, ``steps`` being the cap
    (docs/design.md, "Budgets that converge")"""


@dataclass(frozen=True)
class Study:
    """A named grid: conditions (scenario + overrides) x methods x the profile's seeds."""

    name: str
    title: str
    conditions: tuple[tuple[str, str, dict[str, Any]], ...]
    """(label, preset, overrides) of each column group of the study's table"""
    methods: tuple[str, ...]
    """the rows: method names, or labels of ``variants``"""
    steps: dict[str, int] = field(default_factory=dict)
    """profile name -> budget, where the study departs from the profile's"""
    eval_seed: dict[str, int] = field(default_factory=dict)
    """profile name -> held-out traffic seed, where the study departs from the profile's"""
    condition_seeds: dict[str, dict[str, tuple[int, ...]]] = field(default_factory=dict)
    """condition label -> profile name -> training seeds, where a condition trains more (or other)
    seeds than the profile's"""
    condition_steps: dict[str, dict[str, int]] = field(default_factory=dict)
    """condition label -> profile name -> training budget, where a condition trains longer (or
    shorter) than the study's budget at that profile"""
    variants: dict[str, tuple[str, dict[str, Any], str]] = field(default_factory=dict)
    """row label -> (method, PPOConfig overrides, display name) for rows that are a method with other settings"""
    profiles: dict[str, Profile] = field(default_factory=dict)
    """the study's own profiles, beside the shared :data:`PROFILES`"""
    source: str = ""
    """the file the study was read from, named by its errors ('' for a study made in code)"""
    paper_table: str = ""
    """the paper's table its report prints beside ours (one of PAPER_TABLES; '' for none)"""
    curve: dict[str, tuple[int, int]] = field(default_factory=dict)
    """profile name -> (every, episodes) of the held-out checks during training, the points of the
    learning curves: every ``every`` iterations, on ``episodes`` episodes; a profile not named
    here checks at :data:`DEFAULT_CURVE`"""
    ppo: dict[str, Any] = field(default_factory=dict)
    """PPOConfig overrides of every row (a variant's own override them)"""

    def spec(self, label: str) -> tuple[str, dict[str, Any]]:
        """(method, PPOConfig overrides) of a row: the study's, then the variant's."""
        method, ppo, _ = self.variants.get(label, (label, {}, ""))
        return method, {**self.ppo, **ppo}

    def seeds(self, condition: str, profile: Profile) -> tuple[int, ...]:
        """The training seeds of a learned row under ``condition`` at ``profile``."""
        return self.condition_seeds.get(condition, {}).get(profile.name, profile.seeds)

    def budget(self, condition: str, profile: Profile) -> int:
        """The training budget [agent steps] of a learned row under ``condition`` at ``profile``: the
        condition's own, else the study's, else the profile's."""
        return self.condition_steps.get(condition, {}).get(profile.name, self.steps.get(profile.name, profile.steps))

    def cells(self, profile: Profile) -> list[Cell]:
        out: list[Cell] = []
        eval_seed = self.eval_seed.get(profile.name, profile.eval_seed)
        for label, preset, overrides in self.conditions:
            for row in self.methods:
                method, ppo = self.spec(row)
                cell_overrides = {**profile.overrides, **overrides}
                seeds = self.seeds(label, profile) if method not in RULE_BASED_METHODS else (0,)
                for seed in seeds:
                    out.append(Cell.of(preset, method, seed, cell_overrides, steps=self.budget(label, profile),
                                       episodes_per_iteration=profile.episodes_per_iteration,
                                       eval_episodes=profile.eval_episodes, eval_seed=eval_seed,
                                       ppo={**profile.ppo, **ppo},
                                       curve=self.curve.get(profile.name, DEFAULT_CURVE),
                                       until_flat=profile.until_flat))
        return out

    def all_cells(self) -> list[Cell]:
        """Its cells at every profile it runs at (:attr:`profile_names`)."""
        return [c for name in self.profile_names for c in self.cells(self.profile(name))]

    def row_of(self, cell: Cell, profile: Profile) -> str:
        """The row label of one of this study's cells."""
        for row in self.methods:
            method, ppo = self.spec(row)
            if cell.method == method and cell.train.ppo == from_dict(PPOConfig, {**profile.ppo, **ppo}):
                return row
        raise KeyError(cell.label())

    def display_name(self, row: str) -> str:
        return self.variants[row][2] if row in self.variants else PAPER_NAMES.get(row, row)

    def condition_of(self, cell: Cell) -> str:
        for label, preset, overrides in self.conditions:
            if cell.scenario == preset and all(cell.overrides.get(k) == v for k, v in overrides.items()):
                return label
        raise KeyError(cell.label())

    @property
    def profile_names(self) -> tuple[str, ...]:
        """The profiles the study runs at: the shared ones, then its own."""
        return (*PROFILES, *self.profiles)

    def profile(self, name: str) -> Profile:
        """The study's own profile ``name``, or the shared one."""
        found = self.profiles.get(name) or PROFILES.get(name)
        if found is None:
            raise ConfigError("profile", name, f"one of {', '.join(self.profile_names)}")
        return found


# -- finding and reading a study --------------------------------------------------------------
def study(name_or_path: str | Path) -> Study:
    """A built-in study by name (:data:`BUILTIN_STUDIES`), or the study in a YAML file."""
    text = str(name_or_path)
    if text in STUDIES:
        return STUDIES[text]
    path = Path(text)
    if path.exists() or path.suffix in (".yaml", ".yml") or "/" in text:
        return load_study(path)
    # the benchmarks' studies (run by their `uamp bench` command) are accepted but not offered here
    offered = [name for name in STUDIES if name not in BENCHMARK_STUDIES]
    raise ConfigError("study", text, f"one of {', '.join(offered)}, or the path of a study's YAML file")


def load_study(path: str | Path) -> Study:
    """Read and check (:func:`parse_study`) the study file at ``path``."""
    source = str(path)
    path = Path(path)
    if not path.exists():
        raise StudyError(source, "", "no such file")
    if not path.is_file():
        raise StudyError(source, "", "not a file (a study is a YAML file)")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise StudyError(source, "", f"cannot be read: {exc}") from None
    return parse_study(read_yaml(text, source), source)


class _StrictLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing a key given twice in one mapping (YAML would keep the last)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(None, None, f"the key {key!r} is given twice",
                                                        key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def read_yaml(text: str, source: str) -> Any:
    """The YAML document ``text`` (a key given twice refused); an error is a :class:`StudyError` naming
    ``source`` and the line and column."""
    try:
        return yaml.load(text, Loader=_StrictLoader)  # noqa: S506 (a SafeLoader)
    except yaml.MarkedYAMLError as exc:
        def at(mark: Any) -> str:
            return f"line {mark.line + 1}, column {mark.column + 1}"

        mark = exc.problem_mark or exc.context_mark
        problem = " ".join(str(exc.problem or exc.context or "a syntax error").split())
        if exc.problem and exc.context and exc.context_mark is not None:  # e.g. an unclosed [ ... started here
            problem += f" ({exc.context} at {at(exc.context_mark)})"
        raise StudyError(source, at(mark) if mark is not None else "", f"not valid YAML: {problem}") from None
    except yaml.YAMLError as exc:
        raise StudyError(source, "", f"not valid YAML: {' '.join(str(exc).split())}") from None


def parse_study(data: Any, source: str) -> Study:
    """The study that the mapping ``data`` (a study file's contents) describes, with its form, its
    names and every condition's scenario on its preset checked; ``source`` names it in errors."""
    if not isinstance(data, Mapping):
        raise StudyError(source, "", f"a study is a mapping of {', '.join(STUDY_FIELDS)}, not {_kind(data)}")
    _check_keys(data, "", STUDY_FIELDS, ("name", "title", "conditions", "methods"), source)
    name = _name(data["name"], "name", source)
    title = _text(data["title"], "title", source)
    conditions, condition_seeds, condition_steps = _conditions(data["conditions"], source)
    profiles: dict[str, Profile] = {}
    for p, spec in _mapping(data.get("profiles", {}), "profiles", source).items():
        if p in PROFILES:
            raise StudyError(source, f"profiles.{p}", f"{p!r} is a shared profile ({', '.join(PROFILES)}): change "
                                                      f"its budget with steps: {{{p}: N}}, or name yours otherwise")
        profiles[p] = _profile(p, spec, f"profiles.{p}", source)
    variants = _variants(data.get("variants", {}), source)
    methods = _methods(data["methods"], variants, source)
    steps: dict[str, int] = {}
    for p, n in _mapping(data.get("steps", {}), "steps", source).items():
        _known_profile(p, profiles, f"steps.{p}", source)
        steps[p] = _count(n, f"steps.{p}", source)
    eval_seed: dict[str, int] = {}
    for p, n in _mapping(data.get("eval_seed", {}), "eval_seed", source).items():
        _known_profile(p, profiles, f"eval_seed.{p}", source)
        eval_seed[p] = _eval_seed(n, f"eval_seed.{p}", source)
    for key, per_condition in (("seeds", condition_seeds), ("steps", condition_steps)):
        for label, per_profile in per_condition.items():
            where = f"conditions[{[c[0] for c in conditions].index(label)}].{key}"
            for p in per_profile:
                _known_profile(p, profiles, f"{where}.{p}", source)
    paper_table = data.get("paper_table", "")
    if paper_table not in ("", *PAPER_TABLES):
        raise StudyError.invalid(source, "paper_table", paper_table, f"one of {', '.join(PAPER_TABLES)}")
    ppo = dict(_mapping(data.get("ppo", {}), "ppo", source))
    _check_ppo(ppo, "ppo", source)
    return Study(name, title, conditions, methods, steps=steps, eval_seed=eval_seed, condition_seeds=condition_seeds,
                 condition_steps=condition_steps, variants=variants, profiles=profiles,
                 source=source, paper_table=paper_table, curve=_curves(data.get("curve", {}), profiles, source),
                 ppo=ppo)


def _curves(value: Any, profiles: Mapping[str, Profile], source: str) -> dict[str, tuple[int, int]]:
    out: dict[str, tuple[int, int]] = {}
    for p, spec in _mapping(value, "curve", source).items():
        where = f"curve.{p}"
        _known_profile(p, profiles, where, source)
        _check_keys(spec, where, CURVE_FIELDS, (), source)
        every = spec.get("every", DEFAULT_CURVE[0])
        if not (_is_int(every) and every >= 0):
            raise StudyError.invalid(source, f"{where}.every", every, "an integer >= 0 (iterations; 0: no checks)")
        out[p] = (every, _count(spec.get("episodes", DEFAULT_CURVE[1]), f"{where}.episodes", source))
    return out


def _known_profile(name: Any, profiles: Mapping[str, Profile], where: str, source: str) -> None:
    if name not in PROFILES and name not in profiles:
        raise StudyError(source, where, f"unknown profile {name!r}: one of {', '.join([*PROFILES, *profiles])}")


def _seed_list(value: Any, where: str, source: str) -> tuple[int, ...]:
    if (not isinstance(value, list) or not value or not all(_is_int(s) and 0 <= s <= MAX_SEED for s in value)
            or len(set(value)) != len(value)):
        raise StudyError.invalid(source, where, value, f"a list of distinct integers from 0 to {MAX_SEED}")
    return tuple(value)


def _eval_seed(value: Any, where: str, source: str) -> int:
    if not (_is_int(value) and value >= EVAL_SEED_BASE):
        raise StudyError.invalid(source, where, value,
                                 f"an integer >= {EVAL_SEED_BASE} (held-out traffic: training seeds are below it)")
    return value


def _conditions(value: Any, source: str) -> tuple[tuple[tuple[str, str, dict[str, Any]], ...],
                                                  dict[str, dict[str, tuple[int, ...]]], dict[str, dict[str, int]]]:
    """The conditions, the training seeds of those that name their own (label -> profile -> seeds),
    and the budgets of those that name their own (label -> profile -> agent steps)."""
    if not isinstance(value, list) or not value:
        raise StudyError.invalid(source, "conditions", value, "a list of conditions, each "
                                                              "{label: ..., preset: ..., overrides: {...}}")
    out: list[tuple[str, str, dict[str, Any]]] = []
    seeds: dict[str, dict[str, tuple[int, ...]]] = {}
    steps: dict[str, dict[str, int]] = {}
    for i, cond in enumerate(value):
        where = f"conditions[{i}]"
        _check_keys(cond, where, CONDITION_FIELDS, ("label", "preset"), source)
        label = _text(cond["label"], f"{where}.label", source)
        if label in [c[0] for c in out]:
            raise StudyError(source, f"{where}.label", f"{label!r} is the label of an earlier condition")
        preset = cond["preset"]
        if not isinstance(preset, str):
            raise StudyError.invalid(source, f"{where}.preset", preset, f"one of {', '.join(PRESETS)}")
        if preset not in PRESETS:
            raise StudyError(source, f"{where}.preset", str(ConfigError("scenario", preset, f"one of {', '.join(PRESETS)}")))
        overrides = dict(_mapping(cond.get("overrides", {}), f"{where}.overrides", source))
        _check_scenario(preset, overrides, overrides, where, source)
        out.append((label, preset, overrides))
        if "seeds" in cond:
            seeds[label] = {p: _seed_list(s, f"{where}.seeds.{p}", source)
                            for p, s in _mapping(cond["seeds"], f"{where}.seeds", source).items()}
        if "steps" in cond:
            steps[label] = {p: _count(n, f"{where}.steps.{p}", source)
                            for p, n in _mapping(cond["steps"], f"{where}.steps", source).items()}
    return tuple(out), seeds, steps


def _variants(value: Any, source: str) -> dict[str, tuple[str, dict[str, Any], str]]:
    out: dict[str, tuple[str, dict[str, Any], str]] = {}
    for label, spec in _mapping(value, "variants", source).items():
        where = f"variants.{label}"
        if label in METHODS:
            raise StudyError(source, where, f"{label!r} is a method's name: give the variant another label")
        _check_keys(spec, where, VARIANT_FIELDS, ("method",), source)
        method = spec["method"]
        try:
            check_method(method)
        except MethodError as exc:
            raise StudyError(source, f"{where}.method", str(exc)) from None
        if method in RULE_BASED_METHODS:
            raise StudyError.invalid(source, f"{where}.method", method,
                                     "a learned method (a rule-based one has no PPO settings)")
        ppo = dict(_mapping(spec.get("ppo", {}), f"{where}.ppo", source))
        out[label] = (method, ppo, _text(spec.get("name", label), f"{where}.name", source))
    return out


def _methods(value: Any, variants: Mapping[str, Any], source: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value:
        raise StudyError.invalid(source, "methods", value, "a list of methods (rows), e.g. [mvcm, uamp]")
    rows: list[str] = []
    for i, row in enumerate(value):
        if not isinstance(row, str):
            raise StudyError.invalid(source, f"methods[{i}]", row, "a method name or a row of variants")
        if row not in variants:
            try:
                check_method(row)
            except MethodError as exc:
                more = f", or a row of variants ({', '.join(variants)})" if variants else ""
                raise StudyError(source, f"methods[{i}]", f"{exc}{more}") from None
        if row in rows:
            raise StudyError(source, f"methods[{i}]", f"{row!r} is already a row")
        rows.append(row)
    for label in variants:
        if label not in rows:
            raise StudyError(source, f"variants.{label}", "not a row: add it to methods, or remove it")
    return tuple(rows)


def _flag(value: Any, where: str, source: str) -> bool:
    if not isinstance(value, bool):
        raise StudyError.invalid(source, where, value, "true or false")
    return value


def _profile(name: Any, value: Any, where: str, source: str) -> Profile:
    name = _name(name, where, source)
    _check_keys(value, where, PROFILE_FIELDS, PROFILE_FIELDS[:4], source)
    seeds = _seed_list(value["seeds"], f"{where}.seeds", source)
    overrides = dict(_mapping(value.get("overrides", {}), f"{where}.overrides", source))
    _check_scenario(None, overrides, overrides, where, source)  # on the default road: a profile has no preset
    eval_seed = _eval_seed(value.get("eval_seed", GRID_EVAL_SEED), f"{where}.eval_seed", source)
    return Profile(name, steps=_count(value["steps"], f"{where}.steps", source), seeds=seeds,
                   eval_episodes=_count(value["eval_episodes"], f"{where}.eval_episodes", source),
                   episodes_per_iteration=_count(value["episodes_per_iteration"], f"{where}.episodes_per_iteration",
                                                 source),
                   overrides=overrides, ppo=dict(_mapping(value.get("ppo", {}), f"{where}.ppo", source)),
                   eval_seed=eval_seed, until_flat=_flag(value.get("until_flat", False), f"{where}.until_flat", source))


# -- checking a study at a profile, before anything runs -----------------------------------------
def check_study(st: Study, profile: Profile) -> None:
    """Refuse (:class:`StudyError`) a study that cannot run at ``profile``: a condition whose scenario
    is invalid with the profile's road settings, PPO settings that PPOConfig refuses, or two
    conditions (or rows) whose cells would be one and the same in the report."""
    source = st.source or f"study {st.name}"
    seen: dict[str, str] = {}
    for i, (label, preset, overrides) in enumerate(st.conditions):
        where = f"conditions[{i}]"
        merged = {**profile.overrides, **overrides}
        env = _check_scenario(preset, merged, overrides, where, source, f" (at profile {profile.name})")
        resolved = json.dumps(to_dict(env), sort_keys=True, default=str)
        if resolved in seen:
            raise StudyError(source, where, f"the same scenario as condition {seen[resolved]!r} at profile "
                                            f"{profile.name}: their cells would be one")
        seen[resolved] = label
        first = next(c[0] for c in st.conditions if c[1] == preset
                     and all(merged.get(k) == v for k, v in c[2].items()))
        if first != label:
            raise StudyError(source, where, f"its cells would be reported as condition {first!r} (they have all "
                                            f"its overrides): give {first!r} the setting in which the two differ")
    _check_ppo(profile.ppo, f"profiles.{profile.name}.ppo", source)
    rows: dict[str, str] = {}
    for row in st.methods:
        method, ppo = st.spec(row)
        if row in st.variants:
            _check_ppo(ppo, f"variants.{row}.ppo", source)
        same = repr((method, sorted({**profile.ppo, **ppo}.items())))
        if same in rows:
            raise StudyError(source, f"variants.{row}" if row in st.variants else f"methods[{st.methods.index(row)}]",
                             f"the same method and PPO settings as row {rows[same]!r} at profile {profile.name}")
        rows[same] = row


def _check_scenario(preset: str | None, settings: Mapping[str, Any], overrides: Mapping[str, Any], where: str, source: str,
                    context: str = "") -> Any:
    """The env config of ``preset`` with ``settings``; an error names ``where.overrides.FIELD`` if the
    field it is about is one of ``overrides``, else ``where``."""
    try:
        return env_config_for(preset, settings) if preset is not None else build_env_config(None, settings)
    except ConfigError as exc:
        path = f"{where}.overrides.{exc.field_name}" if exc.field_name in overrides else where
        raise StudyError(source, path, f"{exc}{context}") from None


def _check_ppo(ppo: Mapping[str, Any], where: str, source: str) -> None:
    if not ppo:
        return
    names = [f.name for f in dataclasses.fields(PPOConfig)]
    for key, value in ppo.items():
        if key not in names:
            raise StudyError(source, f"{where}.{key}",
                             f"invalid ppo.{key}={value!r}: not a PPO setting; allowed: {', '.join(names)}")
    if "hidden" in ppo and not isinstance(ppo["hidden"], (list, tuple)):
        raise StudyError.invalid(source, f"{where}.hidden", ppo["hidden"], "a list of layer widths")
    try:
        from_dict(PPOConfig, ppo, prefix="ppo.")
    except ConfigError as exc:
        key = exc.field_name.removeprefix("ppo.")
        raise StudyError(source, f"{where}.{key}" if key in ppo else where, str(exc)) from None
    except (TypeError, ValueError) as exc:
        raise StudyError(source, where, f"PPOConfig refuses these settings: {exc}") from None


# -- small checks ----------------------------------------------------------------------------------
def _check_keys(value: Any, where: str, allowed: tuple[str, ...], required: tuple[str, ...], source: str) -> None:
    if not isinstance(value, Mapping):
        raise StudyError.invalid(source, where, value, f"a mapping of {', '.join(allowed)}")
    for key in value:
        if key not in allowed:
            raise StudyError(source, where, f"unknown key {key!r} (allowed: {', '.join(allowed)})")
    for key in required:
        if key not in value:
            raise StudyError(source, where, f"missing field {key!r}")


def _mapping(value: Any, where: str, source: str) -> Mapping[Any, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise StudyError.invalid(source, where, value, "a mapping (name: value, ...)")
    return value


def _text(value: Any, where: str, source: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise StudyError.invalid(source, where, value, "a non-empty string (quote it if YAML reads it as a "
                                                       "number or a yes/no)")
    return value


def _name(value: Any, where: str, source: str) -> str:
    if not isinstance(value, str) or not _NAME.fullmatch(value):
        raise StudyError.invalid(source, where, value, "a name of letters, digits, '-', '_' and '.' "
                                                       "(it names the report's folder)")
    return value


def _count(value: Any, where: str, source: str) -> int:
    if not (_is_int(value) and value >= 1):
        raise StudyError.invalid(source, where, value, "an integer >= 1")
    return value


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _kind(value: Any) -> str:
    return "an empty file" if value is None else f"a {type(value).__name__}"


# -- the built-in studies and profiles ---------------------------------------------------------------
def _package_file(name: str) -> Any:
    """The contents of ``uamp/experiments/studies/<name>.yaml``."""
    text = resources.files("uamp.experiments").joinpath("studies", f"{name}.yaml").read_text()
    return read_yaml(text, f"{name}.yaml")


PROFILES: dict[str, Profile] = {name: _profile(name, value, name, "profiles.yaml")
                                for name, value in _mapping(_package_file("profiles"), "", "profiles.yaml").items()}
"""the shared budget profiles of ``profiles.yaml``: smoke, demo, paper"""
STUDIES: dict[str, Study] = {name: parse_study(_package_file(name), f"{name}.yaml") for name in BUILTIN_STUDIES}
"""the built-in studies, by name"""


def known_cells(studies: Iterable[Study] = ()) -> dict[str, Cell]:
    """The cells a store's tables tell the settings of results stored before results held their key
    data from (:func:`uamp.experiments.grid.write_tables`): those of the built-in studies and of
    ``studies`` (a user's files), at every profile, by key."""
    every = (*(STUDIES[name] for name in BUILTIN_STUDIES), *studies)
    return {c.key(): c for st in every for c in st.all_cells()}
