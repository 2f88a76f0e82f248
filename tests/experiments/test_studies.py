"""Studies as data: the built-in files give the cells the hard-coded studies gave, a user's file runs,
a malformed one is refused in one line naming the field."""

from __future__ import annotations

import re
from dataclasses import replace
from importlib import resources

import pytest
import yaml
from typer.testing import CliRunner

from uamp.algos.registry import METHODS
from uamp.cli import app
from uamp.experiments.bench import LEARN_EVAL_SEED
from uamp.experiments.grid import Cell, load_results
from uamp.algos.rule_based import REFERENCES
from uamp.experiments.studies import (BUILTIN_STUDIES, CALIBRATED_STUDIES, PROFILES, STUDIES, Profile, Study, StudyError, check_study,
                                      load_study, parse_study, study)

SMOKE_ROAD = {"length_m": 300.0, "num_avs": 3, "warmup_s": 20.0, "max_episode_s": 100.0, "av_window_s": 60.0}


def test_the_shared_profiles_are_the_papers_budgets():
    assert PROFILES == {
        "smoke": Profile("smoke", steps=1_500, seeds=(0,), eval_episodes=2, episodes_per_iteration=2,
                         overrides=SMOKE_ROAD),
        "demo": Profile("demo", steps=100_000, seeds=(0,), eval_episodes=10, episodes_per_iteration=8),
        "paper": Profile("paper", steps=300_000, seeds=(0, 1, 2), eval_episodes=20, episodes_per_iteration=8,
                         eval_seed=2**31 + 1_000_000)}
    assert PROFILES["paper"].eval_seed == LEARN_EVAL_SEED  # the benchmarks' held-out traffic


def test_a_built_in_study_gives_the_cells_written_out_by_hand():
    # density at smoke: each condition's overrides over the smoke road; MVCM has one cell (seed 0)
    expected = []
    for density in (800.0, 1200.0, 1600.0):
        road = {**SMOKE_ROAD, "density_vph": density}
        expected += [Cell.of("3lane", m, 0, road, steps=1_500, episodes_per_iteration=2, eval_episodes=2)
                     for m in ("mvcm", "keep", "max-speed", "safe-follow")]
        expected += [Cell.of("3lane", "rmappo", 0, road, steps=1_500, episodes_per_iteration=2, eval_episodes=2),
                     Cell.of("3lane", "uamp", 0, road, steps=1_500, episodes_per_iteration=2, eval_episodes=2)]
    cells = STUDIES["density"].cells(PROFILES["smoke"])
    assert cells == expected
    assert [c.key() for c in cells] == [c.key() for c in expected]
    assert [c.label() for c in cells][:2] == ["3lane[density_vph=800.0,num_avs=3]/mvcm/s0",
                                              "3lane[density_vph=800.0,num_avs=3]/keep/s0"]
    # ucvl-target at paper: the study's own budget (300k) and a row that is uamp with the literal target
    st = STUDIES["ucvl-target"]
    # and its curve at paper: held-out checks every 20 iterations on 20 episodes
    expected = [Cell.of("3lane", "uamp", s, {}, steps=300_000, episodes_per_iteration=8, eval_episodes=20,
                     eval_seed=LEARN_EVAL_SEED, ppo=ppo, curve=(20, 20))
                for ppo in ({}, {"ucvl_target": "literal"}) for s in (0, 1, 2)]
    cells = st.cells(PROFILES["paper"])
    assert cells == expected
    assert {(c.train.eval_every, c.train.eval_episodes) for c in cells} == {(20, 20)}
    plain = Cell.of("3lane", "uamp", 0, {}, steps=300_000, episodes_per_iteration=8, eval_episodes=20)
    assert plain.key() != cells[0].key()  # a cell with other checks is another cell
    # at a profile the curve does not name, the checks are TrainConfig's (every 10 on 4 episodes)
    assert {(c.train.eval_every, c.train.eval_episodes) for c in st.cells(PROFILES["smoke"])} == {(10, 4)}
    assert len({c.key() for c in cells}) == 6
    assert [st.row_of(c, PROFILES["paper"]) for c in cells] == ["uamp"] * 3 + ["uamp-literal"] * 3
    assert [st.display_name(r) for r in st.methods] == ["UAMP", "UAMP (literal target)"]
    assert {st.condition_of(c) for c in cells} == {"3-Lane"}
    assert st.spec("uamp-literal") == ("uamp", {"ucvl_target": "literal"}) and st.spec("uamp") == ("uamp", {})


def _without_ppo(label: str) -> str:
    """A cell's label without the method's PPO settings (``.../uamp[ucvl_target=literal]/s0`` -> ``.../uamp/s0``)."""
    return re.sub(r"\[[^\]]*\](?=/s\d+$)", "", label)


def test_every_cell_of_a_built_in_study_has_a_label_of_its_own():
    # progress lines, `grid status` and CellBusy messages name cells by label: two cells of one study
    # with the same label (a variant that changes only PPO settings, as ucvl-horizon's
    # uamp-no-ucvl-short does) could not be told apart there
    for name, st in STUDIES.items():
        for profile in st.profile_names:
            cells = st.cells(st.profile(profile))
            labels = {c.key(): c.label() for c in cells}
            assert len(set(labels.values())) == len(labels), (name, profile)
    short = {c.label() for c in STUDIES["ucvl-horizon"].cells(STUDIES["ucvl-horizon"].profile("paper"))}
    assert "3lane[style_mix=aggressive]/uamp-no-ucvl[gae_lambda=0.99,gamma=0.95]/s0" in short
    assert "3lane[style_mix=aggressive]/uamp-no-ucvl/s0" in short
    # store format 1's PPO settings, which every free-flow cell sets, stay out of the label
    assert STUDIES["main-freeflow"].cells(PROFILES["demo"])[-1].label() == "4lane-freeflow/uamp/s0"


def test_every_built_in_study_gives_the_cells_of_the_hard_coded_studies():
    # FROZEN_CELLS: key and label of every cell, in order, computed from the hard-coded studies
    # of uamp/experiments/grid.py before they became files. Those studies ran on wave 1's free-flow
    # traffic; their "-freeflow" files must still name the very same cells (keys and order), so
    # that the committed stores keep serving their reports.
    assert list(STUDIES) == list(BUILTIN_STUDIES)
    assert sorted(FROZEN_CELLS) == sorted(f"{s}/{p}" for s in CALIBRATED_STUDIES for p in PROFILES)
    for name, frozen in FROZEN_CELLS.items():
        study_name, profile_name = name.split("/")
        st = STUDIES[f"{study_name}-freeflow"]
        pr = st.profile(profile_name)
        check_study(st, pr)
        cells = st.cells(pr)
        # labels as they were then: without the method's PPO settings, which labels name since
        assert tuple(f"{c.key()} {_without_ppo(c.label()).replace('-freeflow', '')}" for c in cells) == frozen, name
        # every cell is found again in its row and its condition, as the report looks them up
        for c in cells:
            assert st.row_of(c, pr) in st.methods and st.condition_of(c) in [label for label, _, _ in st.conditions]


@pytest.mark.parametrize("study_name", ["main", "density", "penetration", "styles", "demo"])
def test_the_calibrated_studies_show_the_reference_policies_beside_mvcm(study_name):
    st = STUDIES[study_name]
    cells = st.cells(st.profile("smoke"))
    references = [(c.scenario, c.overrides, c.method) for c in cells if c.method in REFERENCES]
    assert references == [(c.scenario, c.overrides, r) for c in cells if c.method == "mvcm" for r in REFERENCES]
    assert len(references) == 3 * len(st.conditions)


def test_the_studies_folder_holds_the_built_in_studies_and_the_profiles():
    folder = resources.files("uamp.experiments").joinpath("studies")
    files = sorted(p.name for p in folder.iterdir() if p.name.endswith(".yaml"))
    assert files == sorted([*(f"{n}.yaml" for n in BUILTIN_STUDIES), "profiles.yaml"])
    for name in BUILTIN_STUDIES:
        text = folder.joinpath(f"{name}.yaml").read_text()
        assert yaml.safe_load(text)["name"] == name and text.startswith("# ")  # each says why it is as it is
        assert STUDIES[name].source == f"{name}.yaml"
    assert study("ucvl").steps == {"paper": 300_000} and study("main") is STUDIES["main"]


TINY = """\
name: tiny-user-study
title: MVCM on a short 3-lane road
conditions:
  - {label: short, preset: 3lane, overrides: {max_episode_s: 60.0, av_window_s: 30.0}}
methods: [mvcm]
profiles:
  quick: {steps: 200, seeds: [0, 1], eval_episodes: 1, episodes_per_iteration: 1}
"""


def test_a_user_study_file_runs_and_its_store_holds_the_cell(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "my.yaml").write_text(TINY)
    st = load_study("my.yaml")
    assert st.profile_names == ("smoke", "demo", "paper", "quick")
    assert st.profile("quick") == Profile("quick", steps=200, seeds=(0, 1), eval_episodes=1, episodes_per_iteration=1)
    expected = Cell.of("3lane", "mvcm", 0, {**SMOKE_ROAD, "max_episode_s": 60.0, "av_window_s": 30.0}, steps=1_500,
                    episodes_per_iteration=2, eval_episodes=2)
    assert st.cells(st.profile("smoke")) == [expected]
    runner = CliRunner()
    result = runner.invoke(app, ["grid", "run", "my.yaml", "--profile", "smoke", "--store", "store", "--workers", "1"])
    assert result.exit_code == 0, result.output
    said = " ".join(result.output.split())
    assert "study tiny-user-study (MVCM on a short 3-lane road), profile smoke: 1 cells" in said
    results = load_results(tmp_path / "store")
    assert [r["key"] for r in results] == [expected.key()]
    assert results[0]["cell"] == expected.record() and len(results[0]["episodes"]) == 2
    assert results[0]["metrics"]["av_trips"] == 2 * 3
    status = runner.invoke(app, ["grid", "status", "my.yaml", "--profile", "smoke", "--store", "store"])
    assert status.exit_code == 0 and expected.key() in status.output and "yes" in status.output
    report = runner.invoke(app, ["report", "my.yaml", "--profile", "smoke", "--store", "store", "--out", "out"])
    assert report.exit_code == 0, report.output
    md = (tmp_path / "out" / "report.md").read_text()
    assert md.startswith("# MVCM on a short 3-lane road") and "`uamp grid run my.yaml --profile smoke" in md
    assert "| MVCM |" in md


def _study(**changes: object) -> str:
    data: dict[str, object] = {"name": "my-study", "title": "t", "conditions": [{"label": "A", "preset": "3lane"}],
                               "methods": ["mvcm"]}
    data.update(changes)
    return yaml.safe_dump({k: v for k, v in data.items() if v is not None}, sort_keys=False)


VARIANT = {"lit": {"method": "uamp", "ppo": {"ucvl_target": "literl"}}}
MALFORMED = [
    (_study(conditions=[{"label": "A", "preset": "3lane"}, {"label": "B", "preset": "3lane",
                                                            "overrides": {"num_avs": 0}}]),
     "my-study.yaml: conditions[1].overrides.num_avs: invalid num_avs=0: an integer >= 1"),
    (_study(methods=["mvcm", "uamp", "ppo"]),
     f"my-study.yaml: methods[2]: unknown method 'ppo': did you mean 'ippo'? one of {', '.join(METHODS)}"),
    (_study(methods=None), "my-study.yaml: missing field 'methods'"),
    (_study(conditions=None, condition=[{"label": "A", "preset": "3lane"}]),
     "my-study.yaml: unknown key 'condition' (allowed: name, title, conditions, methods, steps, eval_seed, variants, profiles, "
     "paper_table, curve, ppo)"),
    ("name: my-study\ntitle: t\nmethods: [mvcm\n",
     "my-study.yaml: line 4, column 1: not valid YAML: expected ',' or ']', but got '<stream end>' "
     "(while parsing a flow sequence at line 3, column 10)"),
    ("name: my-study\ntitle: a: b\n",
     "my-study.yaml: line 2, column 9: not valid YAML: mapping values are not allowed here"),
    ("", "my-study.yaml: a study is a mapping of name, title, conditions, methods, steps, eval_seed, variants, "
         "profiles, paper_table, curve, ppo, not an empty file"),
    (_study(conditions=[{"label": "A", "preset": "5lane"}]),
     "my-study.yaml: conditions[0].preset: invalid scenario='5lane': one of 2lane, 3lane, 4lane, 2lane-freeflow, 3lane-freeflow, 4lane-freeflow"),
    (_study(conditions=[{"label": "A", "preset": "3lane", "overide": {}}]),
     "my-study.yaml: conditions[0]: unknown key 'overide' (allowed: label, preset, overrides, seeds, steps)"),
    (_study(conditions=[{"label": False, "preset": "3lane"}]),
     "my-study.yaml: invalid conditions[0].label=False: a non-empty string (quote it if YAML reads it as a number or "
     "a yes/no)"),
    (_study(steps={"paper": 0}), "my-study.yaml: invalid steps.paper=0: an integer >= 1"),
    (_study(curve={"papr": {"every": 5}}), "my-study.yaml: curve.papr: unknown profile 'papr': one of smoke, demo, paper"),
    (_study(curve={"paper": {"every": -1}}),
     "my-study.yaml: invalid curve.paper.every=-1: an integer >= 0 (iterations; 0: no checks)"),
    (_study(curve={"paper": {"episodes": 0}}), "my-study.yaml: invalid curve.paper.episodes=0: an integer >= 1"),
    (_study(curve={"paper": {"every": 5, "episode": 3}}),
     "my-study.yaml: curve.paper: unknown key 'episode' (allowed: every, episodes)"),
    (_study(steps={"papr": 300000}), "my-study.yaml: steps.papr: unknown profile 'papr': one of smoke, demo, paper"),
    (_study(eval_seed={"papr": 2**31}), "my-study.yaml: eval_seed.papr: unknown profile 'papr': one of smoke, demo, "
                                        "paper"),
    (_study(eval_seed={"paper": 7}),
     "my-study.yaml: invalid eval_seed.paper=7: an integer >= 2147483648 (held-out traffic: training seeds are below "
     "it)"),
    (_study(conditions=[{"label": "A", "preset": "3lane", "seeds": {"paper": [0, 0]}}]),
     "my-study.yaml: invalid conditions[0].seeds.paper=[0, 0]: a list of distinct integers from 0 to 2147483647"),
    (_study(conditions=[{"label": "A", "preset": "3lane", "seeds": {"papr": [0]}}]),
     "my-study.yaml: conditions[0].seeds.papr: unknown profile 'papr': one of smoke, demo, paper"),
    (_study(conditions=[{"label": "A", "preset": "3lane"}, {"label": "B", "preset": "2lane",
                                                            "steps": {"paper": 0}}]),
     "my-study.yaml: invalid conditions[1].steps.paper=0: an integer >= 1"),
    (_study(conditions=[{"label": "A", "preset": "3lane", "steps": {"paper": 1.5e5}}]),
     "my-study.yaml: invalid conditions[0].steps.paper=150000.0: an integer >= 1"),
    (_study(conditions=[{"label": "A", "preset": "3lane", "steps": {"papr": 600000}}]),
     "my-study.yaml: conditions[0].steps.papr: unknown profile 'papr': one of smoke, demo, paper"),
    (_study(profiles={"quick": {"steps": 10, "seeds": [0], "eval_episodes": 1}}),
     "my-study.yaml: profiles.quick: missing field 'episodes_per_iteration'"),
    (_study(profiles={"smoke": {"steps": 10, "seeds": [0], "eval_episodes": 1, "episodes_per_iteration": 1}}),
     "my-study.yaml: profiles.smoke: 'smoke' is a shared profile (smoke, demo, paper): change its budget with "
     "steps: {smoke: N}, or name yours otherwise"),
    (_study(methods=["mvcm", "lit"], variants={"lit": {"method": "mvcm"}}),
     "my-study.yaml: invalid variants.lit.method='mvcm': a learned method (a rule-based one has no PPO settings)"),
    # refused at the profile (check_study), before anything runs
    (_study(methods=["mvcm", "lit"], variants=VARIANT),
     "my-study.yaml: variants.lit.ppo.ucvl_target: invalid ppo.ucvl_target='literl': one of anchored, literal, centred"),
    (_study(conditions=[{"label": "A", "preset": "3lane"},
                        {"label": "B", "preset": "3lane", "overrides": {"density_vph": 800.0}}]),
     "my-study.yaml: conditions[1]: its cells would be reported as condition 'A' (they have all its overrides): give "
     "'A' the setting in which the two differ"),
    (_study(methods=["uamp", "lit"], variants={"lit": {"method": "uamp"}}),
     "my-study.yaml: variants.lit: the same method and PPO settings as row 'uamp' at profile smoke"),
]


@pytest.mark.parametrize("text, message", MALFORMED)
def test_a_malformed_study_file_is_one_line_naming_the_field(tmp_path, monkeypatch, text, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "my-study.yaml").write_text(text)
    with pytest.raises(StudyError) as err:
        st = load_study("my-study.yaml")
        check_study(st, st.profile("smoke"))
    assert str(err.value) == message and "\n" not in str(err.value)
    for command in (["grid", "run"], ["grid", "status"], ["report"]):
        result = CliRunner().invoke(app, [*command, "my-study.yaml", "--store", "s"])
        assert result.exit_code == 2, result.output
        assert " ".join(result.output.split()) == f"error: {message}"  # the CLI's one line, wrapped at 80 columns
    assert not (tmp_path / "s").exists()


def test_a_condition_valid_alone_is_refused_at_a_profile_it_cannot_run_at(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # 25 AVs fit the full road's 90 s AV window (30 vehicles), not the smoke road's 60 s one (20)
    (tmp_path / "s.yaml").write_text(_study(conditions=[{"label": "A", "preset": "3lane",
                                                         "overrides": {"num_avs": 25}}]))
    st = load_study("s.yaml")
    check_study(st, st.profile("paper"))
    result = CliRunner().invoke(app, ["grid", "run", "s.yaml", "--profile", "smoke", "--store", "store"])
    assert result.exit_code == 2
    line = " ".join(result.output.split())
    assert line.startswith("error: s.yaml: conditions[0].overrides.num_avs: invalid num_avs=25: at most 20")
    assert line.endswith("(at profile smoke)") and not (tmp_path / "store").exists()


@pytest.mark.parametrize("args, message", [
    (["grid", "run", "nosuch.yaml"], "error: nosuch.yaml: no such file"),
    (["grid", "status", "studies/nosuch"], "error: studies/nosuch: no such file"),
    (["report", "nosuch"], "error: invalid study='nosuch': one of main, ablation, density, penetration, styles, demo, "
                           "ucvl, ucvl-target, main-freeflow, ablation-freeflow, density-freeflow, penetration-freeflow, styles-freeflow, demo-freeflow, ucvl-freeflow, ucvl-target-freeflow, ucvl-check, ucvl-horizon, ucvl-centred, budget-2lane, or the path of a study's YAML file"),
])
def test_a_study_that_is_neither_built_in_nor_a_file_is_refused(tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(app, [*args, "--store", "s"])
    assert result.exit_code == 2 and " ".join(result.output.split()) == message
    assert not (tmp_path / "s").exists()


def test_a_user_profile_is_offered_with_the_shared_ones(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "my.yaml").write_text(TINY)
    result = CliRunner().invoke(app, ["grid", "status", "my.yaml", "--profile", "huge", "--store", "s"])
    assert result.exit_code == 2
    assert " ".join(result.output.split()) == "error: invalid --profile='huge': one of smoke, demo, paper, quick"
    result = CliRunner().invoke(app, ["grid", "status", "my.yaml", "--profile", "quick", "--store", "s"])
    assert result.exit_code == 0 and result.output.count("3lane/mvcm/s0") == 1  # rule-based: one cell, seed 0


def test_a_study_made_in_code_names_itself_in_its_errors():
    st = Study("mine", "Mine", (("A", "3lane", {"num_avs": 25}),), ("mvcm",))
    with pytest.raises(StudyError, match=r"^study mine: conditions\[0\]\.overrides\.num_avs: invalid num_avs=25"):
        check_study(st, PROFILES["smoke"])


FROZEN_CELLS: dict[str, tuple[str, ...]] = {
    "main/smoke": (
        "fcbb99aabb131ce8 2lane[num_avs=3]/mvcm/s0",
        "eba56c53c9f393cb 2lane[num_avs=3]/rmappo/s0",
        "a5bd20891cdf2f36 2lane[num_avs=3]/ippo/s0",
        "21d1fddaaf2e4970 2lane[num_avs=3]/pdrl/s0",
        "6b1e21a7d447d6a2 2lane[num_avs=3]/mappo-pis/s0",
        "002d86dad012ef49 2lane[num_avs=3]/uamp/s0",
        "5ff6b818a5302e19 3lane[num_avs=3]/mvcm/s0",
        "15e4af9310e41f10 3lane[num_avs=3]/rmappo/s0",
        "0b87e984e7baa6eb 3lane[num_avs=3]/ippo/s0",
        "4a50a8fd459cc60e 3lane[num_avs=3]/pdrl/s0",
        "e0e24bbf9853f7e9 3lane[num_avs=3]/mappo-pis/s0",
        "10dfe49a002c2d99 3lane[num_avs=3]/uamp/s0",
        "0804de82c2981e75 4lane[num_avs=3]/mvcm/s0",
        "5750698978f37fa9 4lane[num_avs=3]/rmappo/s0",
        "a389c2832da0a763 4lane[num_avs=3]/ippo/s0",
        "c216deaaf6eda805 4lane[num_avs=3]/pdrl/s0",
        "0fd9b7c4be00a017 4lane[num_avs=3]/mappo-pis/s0",
        "701841b49d8477e2 4lane[num_avs=3]/uamp/s0",
    ),
    "main/demo": (
        "da0c18aa43be8b2c 2lane/mvcm/s0",
        "02c77f80bd4247c9 2lane/rmappo/s0",
        "8f4296e88877c5fd 2lane/ippo/s0",
        "56224d6335f8d64a 2lane/pdrl/s0",
        "c7f908983a94f57d 2lane/mappo-pis/s0",
        "2fda298b41829d79 2lane/uamp/s0",
        "24b4b20cc0954889 3lane/mvcm/s0",
        "c4da24db4adc9543 3lane/rmappo/s0",
        "97c4837f111b7d57 3lane/ippo/s0",
        "b3df6802eeed3b0d 3lane/pdrl/s0",
        "bd9a048356f9d447 3lane/mappo-pis/s0",
        "481f51f8357a4bbc 3lane/uamp/s0",
        "b0b65b6fbe4a158a 4lane/mvcm/s0",
        "7a951402fd7edc8e 4lane/rmappo/s0",
        "4130654a76d6048a 4lane/ippo/s0",
        "741e12c6a04df961 4lane/pdrl/s0",
        "4da8b9f8c068716c 4lane/mappo-pis/s0",
        "7dd25044a2f3eef1 4lane/uamp/s0",
    ),
    "main/paper": (
        "67d792762b8258df 2lane/mvcm/s0",
        "6987cea3c047e141 2lane/rmappo/s0",
        "97425145bfd2e00f 2lane/rmappo/s1",
        "f9c619c174201361 2lane/rmappo/s2",
        "7189dc2f82e2a339 2lane/ippo/s0",
        "edd3d352e022fd41 2lane/ippo/s1",
        "77641286ccb6e67c 2lane/ippo/s2",
        "f527975aab146a1c 2lane/pdrl/s0",
        "28497648abe249ce 2lane/pdrl/s1",
        "e1a2e6c6c199b8be 2lane/pdrl/s2",
        "2b059b1c6c6b8102 2lane/mappo-pis/s0",
        "b091e676b57b8ee3 2lane/mappo-pis/s1",
        "57fd5a01aea0fd7f 2lane/mappo-pis/s2",
        "6ef5eb0731c05d02 2lane/uamp/s0",
        "a8dd72f8e531760b 2lane/uamp/s1",
        "f81b4ccf4b41e764 2lane/uamp/s2",
        "34bd23a11bf3ec41 3lane/mvcm/s0",
        "aff7873442e1f00c 3lane/rmappo/s0",
        "a3d6465928c796a6 3lane/rmappo/s1",
        "e85ba3d924970744 3lane/rmappo/s2",
        "4cc6b7e334f91c26 3lane/ippo/s0",
        "e0ffb748e4f77c1a 3lane/ippo/s1",
        "80d6e56c91883f6a 3lane/ippo/s2",
        "4558f0d6a20a5443 3lane/pdrl/s0",
        "fc39289271af2723 3lane/pdrl/s1",
        "ccf9e4bf3737b461 3lane/pdrl/s2",
        "e6723f2f5b106ef4 3lane/mappo-pis/s0",
        "c9ed34acc3e25f1c 3lane/mappo-pis/s1",
        "e4b90771a7d70ee5 3lane/mappo-pis/s2",
        "44bb49b4124980c1 3lane/uamp/s0",
        "cbc500e12ecd4f5c 3lane/uamp/s1",
        "e9f21cb5a6ee0323 3lane/uamp/s2",
        "f32050ddef187ed1 4lane/mvcm/s0",
        "87338a665522267d 4lane/rmappo/s0",
        "38d0a40404309e70 4lane/rmappo/s1",
        "cbfa15670b82cd43 4lane/rmappo/s2",
        "b4b56db67c623689 4lane/ippo/s0",
        "fffebd0f8274b0c9 4lane/ippo/s1",
        "9c944da74a181bcd 4lane/ippo/s2",
        "9cbe569860facbb6 4lane/pdrl/s0",
        "4ad447a8ff46ca27 4lane/pdrl/s1",
        "9e58821026513644 4lane/pdrl/s2",
        "8268d3c80682e153 4lane/mappo-pis/s0",
        "ebac16bce0605cbf 4lane/mappo-pis/s1",
        "aacb1da70ff43ddd 4lane/mappo-pis/s2",
        "a592c33875d8ae28 4lane/uamp/s0",
        "ace48a2a5d036843 4lane/uamp/s1",
        "727f4e133748887d 4lane/uamp/s2",
    ),
    "ablation/smoke": (
        "002d86dad012ef49 2lane[num_avs=3]/uamp/s0",
        "647b5e5d8887f06f 2lane[num_avs=3]/uamp-no-intent/s0",
        "1a3cab8e29cdf460 2lane[num_avs=3]/uamp-no-ucvl/s0",
        "10dfe49a002c2d99 3lane[num_avs=3]/uamp/s0",
        "8beea7de431bf089 3lane[num_avs=3]/uamp-no-intent/s0",
        "9b24745cc5ecc1ce 3lane[num_avs=3]/uamp-no-ucvl/s0",
        "701841b49d8477e2 4lane[num_avs=3]/uamp/s0",
        "603dd55e1312b780 4lane[num_avs=3]/uamp-no-intent/s0",
        "712a3cca922ea948 4lane[num_avs=3]/uamp-no-ucvl/s0",
    ),
    "ablation/demo": (
        "2fda298b41829d79 2lane/uamp/s0",
        "a75ffa5f3ee91a87 2lane/uamp-no-intent/s0",
        "a3e49120aaee1260 2lane/uamp-no-ucvl/s0",
        "481f51f8357a4bbc 3lane/uamp/s0",
        "79bb427b0c13cc36 3lane/uamp-no-intent/s0",
        "3b095e7cc3464165 3lane/uamp-no-ucvl/s0",
        "7dd25044a2f3eef1 4lane/uamp/s0",
        "cd3b1cdebf06ea85 4lane/uamp-no-intent/s0",
        "51cea6a52ab3e6e9 4lane/uamp-no-ucvl/s0",
    ),
    "ablation/paper": (
        "6ef5eb0731c05d02 2lane/uamp/s0",
        "a8dd72f8e531760b 2lane/uamp/s1",
        "f81b4ccf4b41e764 2lane/uamp/s2",
        "bf7abea41dc2f27b 2lane/uamp-no-intent/s0",
        "421eacf701d5907d 2lane/uamp-no-intent/s1",
        "63080405be3d5d4b 2lane/uamp-no-intent/s2",
        "499c4ba122cc0776 2lane/uamp-no-ucvl/s0",
        "3ca18eade88ecf2b 2lane/uamp-no-ucvl/s1",
        "21f832d2395c3d35 2lane/uamp-no-ucvl/s2",
        "44bb49b4124980c1 3lane/uamp/s0",
        "cbc500e12ecd4f5c 3lane/uamp/s1",
        "e9f21cb5a6ee0323 3lane/uamp/s2",
        "3a5790e3fc1cee5b 3lane/uamp-no-intent/s0",
        "28fa2f45eb76bcd0 3lane/uamp-no-intent/s1",
        "12d574c28eb73e59 3lane/uamp-no-intent/s2",
        "9db9b8f0093bc3d5 3lane/uamp-no-ucvl/s0",
        "2c56a75fa933296e 3lane/uamp-no-ucvl/s1",
        "52634fc8fa272458 3lane/uamp-no-ucvl/s2",
        "a592c33875d8ae28 4lane/uamp/s0",
        "ace48a2a5d036843 4lane/uamp/s1",
        "727f4e133748887d 4lane/uamp/s2",
        "481236a62d6a2459 4lane/uamp-no-intent/s0",
        "e31385bcc87e204f 4lane/uamp-no-intent/s1",
        "fc18662dd6309cbd 4lane/uamp-no-intent/s2",
        "2413012ecc924c08 4lane/uamp-no-ucvl/s0",
        "2aa01c5003477b59 4lane/uamp-no-ucvl/s1",
        "0937cdfdcbc9cbc2 4lane/uamp-no-ucvl/s2",
    ),
    "density/smoke": (
        "606b2d90e6ac4f05 3lane[density_vph=800.0,num_avs=3]/mvcm/s0",
        "45a1e3314b153f9a 3lane[density_vph=800.0,num_avs=3]/rmappo/s0",
        "41ff208d3ae7cd1f 3lane[density_vph=800.0,num_avs=3]/uamp/s0",
        "5ff6b818a5302e19 3lane[density_vph=1200.0,num_avs=3]/mvcm/s0",
        "15e4af9310e41f10 3lane[density_vph=1200.0,num_avs=3]/rmappo/s0",
        "10dfe49a002c2d99 3lane[density_vph=1200.0,num_avs=3]/uamp/s0",
        "c2e83c6de0151dcc 3lane[density_vph=1600.0,num_avs=3]/mvcm/s0",
        "6e06f8b955279dec 3lane[density_vph=1600.0,num_avs=3]/rmappo/s0",
        "991173ad5954e952 3lane[density_vph=1600.0,num_avs=3]/uamp/s0",
    ),
    "density/demo": (
        "de41257278df8524 3lane[density_vph=800.0]/mvcm/s0",
        "f174d3d16e5c0f59 3lane[density_vph=800.0]/rmappo/s0",
        "0de4c0f76a907091 3lane[density_vph=800.0]/uamp/s0",
        "24b4b20cc0954889 3lane[density_vph=1200.0]/mvcm/s0",
        "c4da24db4adc9543 3lane[density_vph=1200.0]/rmappo/s0",
        "481f51f8357a4bbc 3lane[density_vph=1200.0]/uamp/s0",
        "34ec69492e838b59 3lane[density_vph=1600.0]/mvcm/s0",
        "f65404d5902f4347 3lane[density_vph=1600.0]/rmappo/s0",
        "71b1c120b000f08f 3lane[density_vph=1600.0]/uamp/s0",
    ),
    "density/paper": (
        "d34b855192515273 3lane[density_vph=800.0]/mvcm/s0",
        "779e5fe3ee4a4722 3lane[density_vph=800.0]/rmappo/s0",
        "5b4d201579c1832a 3lane[density_vph=800.0]/rmappo/s1",
        "9f2234677392996b 3lane[density_vph=800.0]/rmappo/s2",
        "ef7a8bc2ae6ea9d4 3lane[density_vph=800.0]/uamp/s0",
        "96706432b36ecd48 3lane[density_vph=800.0]/uamp/s1",
        "d7010e2d48838fa2 3lane[density_vph=800.0]/uamp/s2",
        "34bd23a11bf3ec41 3lane[density_vph=1200.0]/mvcm/s0",
        "aff7873442e1f00c 3lane[density_vph=1200.0]/rmappo/s0",
        "a3d6465928c796a6 3lane[density_vph=1200.0]/rmappo/s1",
        "e85ba3d924970744 3lane[density_vph=1200.0]/rmappo/s2",
        "44bb49b4124980c1 3lane[density_vph=1200.0]/uamp/s0",
        "cbc500e12ecd4f5c 3lane[density_vph=1200.0]/uamp/s1",
        "e9f21cb5a6ee0323 3lane[density_vph=1200.0]/uamp/s2",
        "26e6c58df4882898 3lane[density_vph=1600.0]/mvcm/s0",
        "6e45cdd8a9bdd8fc 3lane[density_vph=1600.0]/rmappo/s0",
        "7c91947a8a298c22 3lane[density_vph=1600.0]/rmappo/s1",
        "abf4149a5eebf3fe 3lane[density_vph=1600.0]/rmappo/s2",
        "6c0d64d779cad551 3lane[density_vph=1600.0]/uamp/s0",
        "5de0212b9935447e 3lane[density_vph=1600.0]/uamp/s1",
        "74c731c4b1794982 3lane[density_vph=1600.0]/uamp/s2",
    ),
    "penetration/smoke": (
        "54abe793a8bf37e6 3lane[num_avs=5]/mvcm/s0",
        "6fc95bd97a1c328b 3lane[num_avs=5]/rmappo/s0",
        "c9bc0160acc227a6 3lane[num_avs=5]/uamp/s0",
        "292bdac6249980c7 3lane[num_avs=10]/mvcm/s0",
        "2b8ec44280bbe785 3lane[num_avs=10]/rmappo/s0",
        "19d649d835224fd6 3lane[num_avs=10]/uamp/s0",
        "5bb8e5e54f21dfcd 3lane[num_avs=20]/mvcm/s0",
        "8ca7bccf379945f0 3lane[num_avs=20]/rmappo/s0",
        "c349d83241b16c4c 3lane[num_avs=20]/uamp/s0",
    ),
    "penetration/demo": (
        "303a989a36151a90 3lane[num_avs=5]/mvcm/s0",
        "4407b27971ffb0f0 3lane[num_avs=5]/rmappo/s0",
        "002427433a12a242 3lane[num_avs=5]/uamp/s0",
        "24b4b20cc0954889 3lane[num_avs=10]/mvcm/s0",
        "c4da24db4adc9543 3lane[num_avs=10]/rmappo/s0",
        "481f51f8357a4bbc 3lane[num_avs=10]/uamp/s0",
        "3030bcb987502fd9 3lane[num_avs=20]/mvcm/s0",
        "7015ac237cbe6b55 3lane[num_avs=20]/rmappo/s0",
        "8dec5865b6af35e5 3lane[num_avs=20]/uamp/s0",
    ),
    "penetration/paper": (
        "b466dd5742ae2e17 3lane[num_avs=5]/mvcm/s0",
        "0166bf351a2b30f5 3lane[num_avs=5]/rmappo/s0",
        "f9bedee77c99ea8b 3lane[num_avs=5]/rmappo/s1",
        "6fa7adf89bd30aad 3lane[num_avs=5]/rmappo/s2",
        "82d38b426ab0b4bd 3lane[num_avs=5]/uamp/s0",
        "683b65c329647192 3lane[num_avs=5]/uamp/s1",
        "8308d642989d8826 3lane[num_avs=5]/uamp/s2",
        "34bd23a11bf3ec41 3lane[num_avs=10]/mvcm/s0",
        "aff7873442e1f00c 3lane[num_avs=10]/rmappo/s0",
        "a3d6465928c796a6 3lane[num_avs=10]/rmappo/s1",
        "e85ba3d924970744 3lane[num_avs=10]/rmappo/s2",
        "44bb49b4124980c1 3lane[num_avs=10]/uamp/s0",
        "cbc500e12ecd4f5c 3lane[num_avs=10]/uamp/s1",
        "e9f21cb5a6ee0323 3lane[num_avs=10]/uamp/s2",
        "5812ddb47c5e4d98 3lane[num_avs=20]/mvcm/s0",
        "f1e8c56eb272ac7d 3lane[num_avs=20]/rmappo/s0",
        "fa946b1a83385bca 3lane[num_avs=20]/rmappo/s1",
        "2bd5e76317752bbd 3lane[num_avs=20]/rmappo/s2",
        "78ba3e3bdf4eacf1 3lane[num_avs=20]/uamp/s0",
        "1a459b3dd07df869 3lane[num_avs=20]/uamp/s1",
        "a34e97e373c325d3 3lane[num_avs=20]/uamp/s2",
    ),
    "styles/smoke": (
        "a6f476ed21021d2f 3lane[num_avs=3,style_mix=cautious]/mvcm/s0",
        "d79349e570bcefde 3lane[num_avs=3,style_mix=cautious]/rmappo/s0",
        "c8a182cba6ff9511 3lane[num_avs=3,style_mix=cautious]/uamp/s0",
        "5ff6b818a5302e19 3lane[num_avs=3,style_mix=balanced]/mvcm/s0",
        "15e4af9310e41f10 3lane[num_avs=3,style_mix=balanced]/rmappo/s0",
        "10dfe49a002c2d99 3lane[num_avs=3,style_mix=balanced]/uamp/s0",
        "440e459a6b026c2b 3lane[num_avs=3,style_mix=aggressive]/mvcm/s0",
        "5b9d66445cd7e847 3lane[num_avs=3,style_mix=aggressive]/rmappo/s0",
        "0b0a5a6c656380c6 3lane[num_avs=3,style_mix=aggressive]/uamp/s0",
    ),
    "styles/demo": (
        "0be4d659dc5ab3a2 3lane[style_mix=cautious]/mvcm/s0",
        "f162445ea8ae7e2f 3lane[style_mix=cautious]/rmappo/s0",
        "0600456602d367aa 3lane[style_mix=cautious]/uamp/s0",
        "24b4b20cc0954889 3lane[style_mix=balanced]/mvcm/s0",
        "c4da24db4adc9543 3lane[style_mix=balanced]/rmappo/s0",
        "481f51f8357a4bbc 3lane[style_mix=balanced]/uamp/s0",
        "a1cb0b8e64ff89a3 3lane[style_mix=aggressive]/mvcm/s0",
        "36e53dac38c031cc 3lane[style_mix=aggressive]/rmappo/s0",
        "f03847b775178e91 3lane[style_mix=aggressive]/uamp/s0",
    ),
    "styles/paper": (
        "386047abab6d77bb 3lane[style_mix=cautious]/mvcm/s0",
        "a89991be5343881e 3lane[style_mix=cautious]/rmappo/s0",
        "82ffd26ba3a5784f 3lane[style_mix=cautious]/rmappo/s1",
        "1772a4727914a929 3lane[style_mix=cautious]/rmappo/s2",
        "9b8d59ac1e540bd6 3lane[style_mix=cautious]/uamp/s0",
        "9972c20879437559 3lane[style_mix=cautious]/uamp/s1",
        "dcd61012a9934735 3lane[style_mix=cautious]/uamp/s2",
        "34bd23a11bf3ec41 3lane[style_mix=balanced]/mvcm/s0",
        "aff7873442e1f00c 3lane[style_mix=balanced]/rmappo/s0",
        "a3d6465928c796a6 3lane[style_mix=balanced]/rmappo/s1",
        "e85ba3d924970744 3lane[style_mix=balanced]/rmappo/s2",
        "44bb49b4124980c1 3lane[style_mix=balanced]/uamp/s0",
        "cbc500e12ecd4f5c 3lane[style_mix=balanced]/uamp/s1",
        "e9f21cb5a6ee0323 3lane[style_mix=balanced]/uamp/s2",
        "2af993d4d5ec0c1d 3lane[style_mix=aggressive]/mvcm/s0",
        "9b18c1ea196bb328 3lane[style_mix=aggressive]/rmappo/s0",
        "c74176a74f16dc6c 3lane[style_mix=aggressive]/rmappo/s1",
        "82d252d7950cf210 3lane[style_mix=aggressive]/rmappo/s2",
        "51d8711e89488d5f 3lane[style_mix=aggressive]/uamp/s0",
        "8a86334050657189 3lane[style_mix=aggressive]/uamp/s1",
        "2c4b9c3e2ba2fcad 3lane[style_mix=aggressive]/uamp/s2",
    ),
    "demo/smoke": (
        "5ff6b818a5302e19 3lane[num_avs=3]/mvcm/s0",
        "15e4af9310e41f10 3lane[num_avs=3]/rmappo/s0",
        "10dfe49a002c2d99 3lane[num_avs=3]/uamp/s0",
    ),
    "demo/demo": (
        "24b4b20cc0954889 3lane/mvcm/s0",
        "c4da24db4adc9543 3lane/rmappo/s0",
        "481f51f8357a4bbc 3lane/uamp/s0",
    ),
    "demo/paper": (
        "34bd23a11bf3ec41 3lane/mvcm/s0",
        "aff7873442e1f00c 3lane/rmappo/s0",
        "a3d6465928c796a6 3lane/rmappo/s1",
        "e85ba3d924970744 3lane/rmappo/s2",
        "44bb49b4124980c1 3lane/uamp/s0",
        "cbc500e12ecd4f5c 3lane/uamp/s1",
        "e9f21cb5a6ee0323 3lane/uamp/s2",
    ),
    "ucvl/smoke": (
        "10dfe49a002c2d99 3lane[num_avs=3]/uamp/s0",
        "9b24745cc5ecc1ce 3lane[num_avs=3]/uamp-no-ucvl/s0",
        "15e4af9310e41f10 3lane[num_avs=3]/rmappo/s0",
    ),
    "ucvl/demo": (
        "481f51f8357a4bbc 3lane/uamp/s0",
        "3b095e7cc3464165 3lane/uamp-no-ucvl/s0",
        "c4da24db4adc9543 3lane/rmappo/s0",
    ),
    "ucvl/paper": (
        "29aac3210d344065 3lane/uamp/s0",
        "6fa98f87001c4f68 3lane/uamp/s1",
        "379aa2bbc92bac82 3lane/uamp/s2",
        "dd4edc908335efbd 3lane/uamp-no-ucvl/s0",
        "7066f01ac37e29de 3lane/uamp-no-ucvl/s1",
        "0ecbeafa612f8d40 3lane/uamp-no-ucvl/s2",
        "eb234e99b44b5348 3lane/rmappo/s0",
        "49adc742f5d1d1d3 3lane/rmappo/s1",
        "0060955e4796708b 3lane/rmappo/s2",
    ),
    "ucvl-target/smoke": (
        "10dfe49a002c2d99 3lane[num_avs=3]/uamp/s0",
        "fd78ad48b8c29403 3lane[num_avs=3]/uamp/s0",
    ),
    "ucvl-target/demo": (
        "481f51f8357a4bbc 3lane/uamp/s0",
        "458fc20220f23fca 3lane/uamp/s0",
    ),
    "ucvl-target/paper": (
        "29aac3210d344065 3lane/uamp/s0",
        "6fa98f87001c4f68 3lane/uamp/s1",
        "379aa2bbc92bac82 3lane/uamp/s2",
        "84725e72431a7a64 3lane/uamp/s0",
        "d52a8c46b3927281 3lane/uamp/s1",
        "8b1439beb41c3bbe 3lane/uamp/s2",
    ),
}


@pytest.mark.parametrize("profile", ["smoke", "demo", "paper"])
def test_the_calibrated_studies_share_the_cells_they_have_in_common(profile):
    # demo's cells are main's 3-Lane ones, and penetration's and density's medium
    # conditions hold main's 3-Lane MVCM, rMAPPO and UAMP: each of these is trained once
    main = {c.key() for c in STUDIES["main"].cells(STUDIES["main"].profile(profile))}
    demo = STUDIES["demo"].cells(STUDIES["demo"].profile(profile))
    assert {c.key() for c in demo} <= main, [c.label() for c in demo if c.key() not in main]
    for name, label in (("density", "Medium"), ("styles", "Medium")):
        st = STUDIES[name]
        shared = [c for c in st.cells(st.profile(profile)) if st.condition_of(c) == label]
        assert shared and {c.key() for c in shared} <= main, (name, [c.label() for c in shared if c.key() not in main])


def test_the_paper_profile_trains_the_benchmarks_and_checks_cells_once():
    # the paper profile has the learning benchmark's budget and held-out traffic, and the same in-training
    # checks: every cell of `uamp bench learn` is one of main's but its 2-lane learned ones (main trains
    # those twice as long), and ucvl-check's cells at seeds 0-2 are styles' Aggressive ones, and density's
    # High ones but the learned (density trains those twice as long)
    def keys(name: str, profile: str) -> dict[str, Cell]:
        st = STUDIES[name]
        return {c.key(): c for c in st.cells(st.profile(profile))}

    main, styles, density = keys("main", "paper"), keys("styles", "paper"), keys("density", "paper")
    bench = keys("bench-learn", "bench")
    assert len(bench) == 3 * 4 + 3 * 2 * 3
    assert sorted(c.label() for k, c in bench.items() if k not in main) == [
        f"2lane/{m}/s{s}" for m in ("ippo", "rmappo") for s in (0, 1, 2)]
    assert set(bench) <= set(main) | set(keys("budget-2lane", "paper"))
    check = keys("ucvl-check", "check")
    st = STUDIES["ucvl-check"]
    for label, study_keys, learned in (("Aggressive", styles, 2 * 3), ("High density", density, 0)):
        shared = [c for c in check.values() if st.condition_of(c) == label and c.method in ("mvcm", "rmappo", "uamp")
                  and c.seed <= 2]
        assert len(shared) == 1 + 2 * 3, label
        assert sum(c.key() in study_keys for c in shared) == 1 + learned, label
    assert all(c.steps == (600_000 if c.scenario == "2lane" else 300_000) and c.eval_seed == LEARN_EVAL_SEED
               for c in main.values() if c.learned)


def test_ucvl_horizon_trains_only_its_shorter_discount_and_takes_the_rest_from_ucvl_check():
    check = {c.key() for c in STUDIES["ucvl-check"].cells(STUDIES["ucvl-check"].profile("check"))}
    st = STUDIES["ucvl-horizon"]
    cells = st.cells(st.profile("check"))
    by_method = {}
    for c in cells:
        by_method.setdefault((c.method, c.train.ppo.gamma, c.train.ppo.gae_lambda), set()).add(c.seed)
    assert by_method == {("uamp", 0.99, 0.95): {0, 1, 2}, ("uamp-no-ucvl", 0.99, 0.95): {0, 1, 2},
                         ("uamp-no-ucvl", 0.95, 0.99): {0, 1, 2}}
    new = [c for c in cells if c.key() not in check]
    assert sorted((c.method, c.train.ppo.gamma, c.seed) for c in new) == [("uamp-no-ucvl", 0.95, s) for s in (0, 1, 2)]
    # the variant differs from its method's cell in the discount and lambda alone, with UAMP's gamma * lambda
    same_seed = {(c.method, c.seed): c for c in cells if c.key() in check}
    for c in new:
        twin = same_seed[("uamp-no-ucvl", c.seed)]
        assert replace(c.train, ppo=replace(c.train.ppo, gamma=0.99, gae_lambda=0.95)) == twin.train
        assert c.key() != twin.key()
        assert abs(c.train.ppo.gamma * c.train.ppo.gae_lambda - 0.99 * 0.95) < 0.001


def test_ucvl_centred_trains_only_the_centred_target_and_takes_the_rest_from_the_ablation():
    ablation = {c.key(): c for c in STUDIES["ablation"].cells(PROFILES["paper"])}
    st = STUDIES["ucvl-centred"]
    cells = st.cells(st.profile("paper"))
    new = [c for c in cells if c.key() not in ablation]
    assert sorted((c.scenario, c.method, c.train.ppo.ucvl_target, c.seed) for c in new) == \
        [(lane, "uamp", "centred", s) for lane in ("2lane", "3lane") for s in (0, 1, 2)]
    shared = {(c.scenario, c.method, c.seed) for c in cells if c.key() in ablation}
    assert shared == {(lane, m, s) for lane in ("2lane", "3lane") for m in ("uamp", "uamp-no-ucvl") for s in (0, 1, 2)}
    # the centred cell is UAMP's in every setting but the target
    for c in new:
        twin = next(a for a in ablation.values() if (a.scenario, a.method, a.seed) == (c.scenario, "uamp", c.seed))
        assert replace(c.train, ppo=replace(c.train.ppo, ucvl_target="anchored")) == twin.train


def test_the_secondary_conditions_no_other_study_shares_train_two_paper_seeds():
    # docs/design.md, "Compute": the cut of the secondary studies' seeds, 105 learned cells to 97
    expected = {("density", "Low"): {0, 1}, ("density", "Medium"): {0, 1, 2}, ("density", "High"): {0, 1, 2},
                ("penetration", "5 AVs"): {0, 1}, ("penetration", "10 AVs"): {0, 1, 2},
                ("penetration", "20 AVs"): {0, 1}, ("styles", "Cautious"): {0, 1},
                ("styles", "Medium"): {0, 1, 2}, ("styles", "Aggressive"): {0, 1, 2}}
    seen = {}
    for name in ("density", "penetration", "styles"):
        st = STUDIES[name]
        for c in st.cells(st.profile("paper")):
            if c.learned:
                seen.setdefault((name, st.condition_of(c)), set()).add(c.seed)
    assert seen == expected
    main = {c.key() for c in STUDIES["main"].cells(PROFILES["paper"])}
    learned = set()
    for name in ("main", "ablation", "density", "penetration", "styles"):
        learned |= {c.key() for c in STUDIES[name].cells(STUDIES[name].profile("paper")) if c.learned}
    assert len(learned) == 97 and len([k for k in learned if k in main]) == 3 * 5 * 3


def test_two_lanes_train_twice_the_paper_budget_in_every_study_that_holds_them():
    # docs/design.md, "Compute": 600k agent steps on 2 lanes and at High density at the paper
    # profile, 300k elsewhere
    budgets: dict[tuple[str, str], set[int]] = {}
    for name in ("main", "ablation", "ucvl-centred", "density", "penetration", "styles"):
        st = STUDIES[name]
        for c in st.cells(st.profile("paper")):
            if c.learned:
                budgets.setdefault((name, c.scenario), set()).add(c.steps)
    assert budgets == {**{(n, "2lane"): {600_000} for n in ("main", "ablation", "ucvl-centred")},
                       **{(n, lane): {300_000} for n in ("main", "ablation") for lane in ("3lane", "4lane")},
                       ("ucvl-centred", "3lane"): {300_000}, ("density", "3lane"): {300_000, 600_000},
                       **{(n, "3lane"): {300_000} for n in ("penetration", "styles")}}
    density = STUDIES["density"]
    assert {density.condition_of(c) for c in density.cells(PROFILES["paper"]) if c.steps == 600_000} == {"High"}
    # other profiles keep their own budget on 2 lanes too
    main = STUDIES["main"]
    assert {c.steps for c in main.cells(PROFILES["smoke"]) if c.learned} == {PROFILES["smoke"].steps}
    # the studies still share their 2-lane cells: the ablation's UAMP is the main table's
    main_keys = {c.key() for c in main.cells(PROFILES["paper"])}
    ablation = STUDIES["ablation"]
    uamp_2lane = {c.key() for c in ablation.cells(ablation.profile("paper")) if c.scenario == "2lane"
                  and c.method == "uamp"}
    assert len(uamp_2lane) == 3 and uamp_2lane <= main_keys
    # a condition's budget wins over the study's, which wins over the profile's
    own = parse_study({"name": "own", "title": "t", "methods": ["mvcm", "ippo"], "steps": {"smoke": 2000},
                       "conditions": [{"label": "A", "preset": "3lane", "steps": {"smoke": 3000}},
                                      {"label": "B", "preset": "2lane"}]}, "own.yaml")
    assert sorted((own.condition_of(c), c.method, c.steps) for c in own.cells(PROFILES["smoke"])) == [
        ("A", "ippo", 3000), ("A", "mvcm", 3000), ("B", "ippo", 2000), ("B", "mvcm", 2000)]
    assert own.budget("A", PROFILES["demo"]) == PROFILES["demo"].steps


def test_budget_2lane_keeps_the_2_lane_cells_of_the_shorter_budget():
    # the 300k cells of the main table and the ablation on 2 lanes, the ones trained before those
    # studies went to 600k there: the same settings as main's 2-lane cells in all but the budget
    st = STUDIES["budget-2lane"]
    cells = st.cells(st.profile("paper"))
    main = [c for c in STUDIES["main"].cells(PROFILES["paper"]) if c.scenario == "2lane"]
    ablation = [c for c in STUDIES["ablation"].cells(STUDIES["ablation"].profile("paper")) if c.scenario == "2lane"]
    twins = {c.key(): c for c in (*main, *ablation)}
    assert len(cells) == len(twins) == 4 + 7 * 3
    assert {c.key() for c in cells}.isdisjoint({c.key() for c in main if c.learned})
    assert {c.key() for c in cells if not c.learned} == {c.key() for c in main if not c.learned}
    for c in cells:
        if c.learned:
            assert c.steps == 300_000
            assert replace(c, train=replace(c.train, total_steps=600_000)).key() in twins


def test_a_condition_may_train_more_seeds_than_its_profile():
    st = STUDIES["ablation"]
    cells = st.cells(st.profile("paper"))
    seeds = {(st.condition_of(c), c.method): set() for c in cells}
    for c in cells:
        seeds[(st.condition_of(c), c.method)].add(c.seed)
    assert seeds == {(cond, m): ({0, 1, 2, 3, 4} if cond == "3-Lane" else {0, 1, 2})
                     for cond in ("2-Lane", "3-Lane", "4-Lane") for m in ("uamp", "uamp-no-intent", "uamp-no-ucvl")}
    assert st.seeds("3-Lane", st.profile("smoke")) == (0,)  # the profile's seeds where the condition names none
    main = {c.key() for c in STUDIES["main"].cells(PROFILES["paper"])}
    assert {c.key() for c in cells if c.method == "uamp" and c.seed <= 2} <= main
    # a rule-based row keeps its one cell under a condition with seeds of its own
    own = parse_study({"name": "own", "title": "t", "methods": ["mvcm", "ippo"],
                       "conditions": [{"label": "A", "preset": "3lane", "seeds": {"smoke": [4, 7]}}]}, "own.yaml")
    assert sorted((c.method, c.seed) for c in own.cells(PROFILES["smoke"])) == [("ippo", 4), ("ippo", 7), ("mvcm", 0)]
