"""The claims table: the paper's claims measured on a store, each expected figure worked out by hand here."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from uamp.atomic import write_json
from uamp.claims import (DIRECTION, INCONCLUSIVE, NOT_MEASURED, NOT_TESTED, REFUTED, REPRODUCED, Claim, Margin,
                         claims_document, judge, load_claims, write_claims)
from uamp.cli import app
from uamp.experiments.grid import cell_dir
from uamp.experiments.studies import PROFILES, STUDIES
from uamp.report import PAPER_MAIN, PAPER_TRAVEL_JACC, to_markdown

STUDY_FILES = Path(__file__).resolve().parents[1] / "uamp" / "experiments" / "studies"

# The paper's tables, typed from the paper: (condition, method) -> value, per metric.
T1 = {  # Table 1: V_avg, T_travel, J_acc, R_success
    "mvcm": {"2-Lane": (13.236, 38.400, 0.551, 1.000), "3-Lane": (14.739, 34.700, 0.368, 1.000),
             "4-Lane": (20.529, 25.500, 0.617, 1.000)},
    "rmappo": {"2-Lane": (7.993, 58.900, 0.299, 0.850), "3-Lane": (15.135, 49.400, 0.658, 0.910),
               "4-Lane": (21.443, 24.400, 0.855, 1.000)},
    "ippo": {"2-Lane": (14.514, 41.200, 0.243, 1.000), "3-Lane": (13.373, 45.400, 0.306, 0.960),
             "4-Lane": (22.579, 23.500, 0.869, 1.000)},
    "pdrl": {"2-Lane": (11.894, 53.333, 0.516, 0.940), "3-Lane": (14.505, 38.200, 0.273, 0.980),
             "4-Lane": (18.955, 24.200, 0.832, 0.980)},
    "mappo-pis": {"2-Lane": (11.840, 62.500, 0.422, 0.910), "3-Lane": (12.301, 55.200, 0.209, 0.960),
                  "4-Lane": (20.623, 27.800, 0.632, 1.000)},
    "uamp": {"2-Lane": (15.242, 38.400, 0.143, 1.000), "3-Lane": (17.472, 31.600, 0.203, 1.000),
             "4-Lane": (20.286, 21.300, 0.567, 1.000)},
}
T1_COLUMNS = ("V_avg", "T_travel", "J_acc", "R_success")
T2 = {  # Table 2: T_travel, J_acc of MVCM, rMAPPO, UAMP
    "Low": {"mvcm": (18.220, 0.668), "rmappo": (15.80, 0.982), "uamp": (15.500, 0.099)},
    "Medium": {"mvcm": (14.827, 0.885), "rmappo": (14.70, 0.787), "uamp": (14.000, 0.454)},
    "High": {"mvcm": (22.300, 0.897), "rmappo": (21.88, 0.522), "uamp": (19.500, 0.399)},
}
T3 = {  # Table 3
    "Cautious": {"mvcm": (14.611, 0.901), "rmappo": (12.90, 0.819), "uamp": (11.400, 0.164)},
    "Medium": {"mvcm": (14.827, 0.885), "rmappo": (14.70, 0.787), "uamp": (14.000, 0.454)},
    "Aggressive": {"mvcm": (19.500, 1.042), "rmappo": (18.200, 0.762), "uamp": (20.900, 0.174)},
}


def _table_value(study: str, condition: str, method: str, metric: str) -> float | None:
    """The paper's printed number of a cell of its tables, from the tables typed above."""
    if study == "main":
        return T1[method][condition][T1_COLUMNS.index(metric)]
    table = {"density": T2, "styles": T3}.get(study)
    if table is None or metric not in ("T_travel", "J_acc"):
        return None
    return table[condition][method][("T_travel", "J_acc").index(metric)]


# -- a synthetic store ----------------------------------------------------------------------------
# The main study at the paper profile (seeds 0, 1, 2), 2-Lane only, two held-out episodes per cell.
# Per (method, seed): the metrics of episodes 0 and 1.
EPISODES = {
    "uamp": {s: ({"V_avg": 10.0, "T_travel": t[0], "J_acc": 0.3, "R_success": 1.0},
                 {"V_avg": 12.0, "T_travel": t[1], "J_acc": 0.3, "R_success": 1.0})
             for s, t in {0: (30.0, 32.0), 1: (31.0, 29.0), 2: (30.0, 30.0)}.items()},
    "rmappo": {s: ({"V_avg": 9.0, "T_travel": t[0], "J_acc": 0.5, "R_success": 0.5},
                   {"V_avg": 9.0, "T_travel": t[1], "J_acc": 0.5, "R_success": 1.0})
               for s, t in {0: (40.0, 42.0), 1: (41.0, 39.0), 2: (40.0, 40.0)}.items()},
    "ippo": {s: ({"V_avg": 9.0, "T_travel": 35.0, "J_acc": 0.2, "R_success": 1.0},
                 {"V_avg": 9.0, "T_travel": 35.0, "J_acc": 0.25, "R_success": 1.0}) for s in (0, 1, 2)},
    "pdrl": {s: ({"V_avg": 11.0, "T_travel": 35.0, "J_acc": 0.29, "R_success": 1.0},
                 {"V_avg": 11.0, "T_travel": 35.0, "J_acc": 0.29, "R_success": 1.0}) for s in (0, 1, 2)},
    "mvcm": {0: ({"V_avg": 11.0, "T_travel": 36.0, "J_acc": 0.6, "R_success": 1.0},
                 {"V_avg": 11.0, "T_travel": 36.0, "J_acc": 0.6, "R_success": 1.0})},
}
MARGINS = {"V_avg": Margin(relative=0.05), "T_travel": Margin(relative=0.05), "J_acc": Margin(relative=0.05),
           "R_success": Margin(absolute=0.02)}


def _store(root: Path, episodes=EPISODES, condition: str = "2-Lane") -> Path:
    study, profile = STUDIES["main"], PROFILES["paper"]
    for c in study.cells(profile):
        mine = episodes.get(c.method, {}).get(c.seed)
        if study.condition_of(c) != condition or mine is None:
            continue
        write_json(cell_dir(root, c) / "result.json", {
            "format": "uamp-grid-cell", "key": c.key(), "cell": c.record(), "versions": {"uamp": "test"},
            "train": {}, "train_wall_s": 0.0,
            "episodes": [{"episode": e, "eval_seed": 99, **m} for e, m in enumerate(mine)],
            "metrics": {**mine[0], "collisions": 0, "teleports": 0, "timeouts": 0, "av_trips": 20}})
    return root


def _claim(id_: str, kind: str, metric: str, methods: tuple[str, ...], paper, condition: str = "2-Lane",
           test: str = "") -> Claim:
    return Claim(id_, id_, "§4.2", kind, paper, study="main", condition=condition, metric=metric, methods=methods,
                 profile="paper", test=test or ("equivalence" if kind == "level" else "superiority"))


def test_each_verdict_level_as_the_hand_computed_interval_over_training_runs_says(tmp_path):
    store = _store(tmp_path / "store")
    claims = [
        _claim("travel", "relative_change", "T_travel", ("uamp", "rmappo"), -34.8),
        _claim("comfort", "relative_change", "J_acc", ("uamp", "ippo"), -41.2),
        _claim("speed", "ordering", "V_avg", ("uamp", "mvcm"), (15.242, 13.236)),
        _claim("calmer", "ordering", "J_acc", ("uamp", "mvcm"), (0.3, 0.6)),
        _claim("calmer-paper", "ordering", "J_acc", ("uamp", "mvcm"), (0.143, 0.551)),
        _claim("quicker", "ordering", "T_travel", ("rmappo", "uamp"), "qualitative"),
        _claim("success", "level", "R_success", ("mvcm",), 1.0),
        _claim("elsewhere", "ordering", "T_travel", ("uamp", "rmappo"), "qualitative", condition="3-Lane"),
    ]
    rows = {r.claim.id: r for r in judge(claims, store, margins=MARGINS, resamples=4000)}

    # T_travel, one value per training run (the mean of its two episodes): UAMP 31, 30, 30 against rMAPPO 41, 40,
    # 40, so (91 - 121) / 121 = -24.79%; every run is 10 shorter, so every resample is -10 / (rMAPPO's mean, in
    # [40, 41]): below 0 as claimed, far from the paper's -34.8%: the direction, not the size
    travel = rows["travel"]
    assert travel.measure.value == pytest.approx(100 * (91 - 121) / 121)
    assert -100 * 10 / 40 - 1e-9 <= travel.measure.low <= travel.measure.high <= -100 * 10 / 41 + 1e-9
    assert (travel.verdict, travel.paper_inside, travel.measure.n, travel.measure.unit) == (DIRECTION, False, (3,),
                                                                                             "runs")
    # the pooled figure of the reports stays beside it, over the six (seed, episode) pairs
    assert travel.measure.pooled.pairs == 6 and travel.measure.pooled.value == pytest.approx(100 * (182 - 242) / 242)

    # J_acc: UAMP 0.3, IPPO 0.225 in every run: +33.3% in every resample, against a claimed reduction
    comfort = rows["comfort"]
    assert comfort.measure.value == pytest.approx(100 * 0.075 / 0.225) and comfort.verdict == REFUTED
    assert comfort.measure.low == pytest.approx(comfort.measure.high)

    # V_avg: MVCM's one cell (11 on both episodes) meets each UAMP run (10 and 12: 11): 0 in every run, so no
    # resample leaves 0 (p = 1) and the table's +2.006 is outside [0, 0]
    speed = rows["speed"]
    assert (speed.measure.value, speed.measure.low, speed.measure.high) == (0.0, 0.0, 0.0)
    assert speed.verdict == INCONCLUSIVE and speed.paper_inside is False and speed.measure.p == 1.0

    # J_acc 0.3 - 0.6 = -0.3 in every run, lower is better: the paper's -0.3 lies in [-0.3, -0.3] (reproduced),
    # the table's 0.143 - 0.551 = -0.408 does not (its direction only)
    assert rows["calmer"].measure.value == pytest.approx(-0.3) and rows["calmer"].verdict == REPRODUCED
    assert rows["calmer-paper"].verdict == DIRECTION and rows["calmer-paper"].paper_inside is False
    # every resample lies on the claim's side: p = 2 x (0 + 1) / (4000 + 1)
    assert rows["calmer"].measure.p == pytest.approx(2 / 4001)
    # T_travel rMAPPO - UAMP = +10 in every run, lower is better: rMAPPO is not the quicker one
    assert rows["quicker"].measure.value == pytest.approx(10.0) and rows["quicker"].verdict == REFUTED
    assert rows["quicker"].paper_inside is None  # qualitative: no value to compare

    # a rule-based level is measured over its episodes: 1.0 and 1.0, inside 1.000 ± 0.02
    success = rows["success"]
    assert (success.verdict, success.measure.value, success.measure.n, success.measure.unit) == (
        REPRODUCED, 1.0, (2,), "episodes")
    assert success.measure.boundary == "[0.98, 1.02]"

    gone = rows["elsewhere"]  # no 3-Lane cell in the store: named, not guessed
    assert gone.verdict == NOT_MEASURED and gone.measure is None and gone.holm == NOT_MEASURED
    assert gone.note == "missing in main / 3-Lane: UAMP (3 of 3 cells), rMAPPO (3 of 3 cells)"

    # the table counts the verdicts by metric (the order of METRICS) and by section (all eight are §4.2)
    md = to_markdown(claims_document(list(rows.values()), [], store=store, traffic="calibrated", profile="paper",
                                     cells=(0, 0), command="c"))
    assert ("V_avg 1 inconclusive (1 claim); 1 inconclusive (1 claim); T_travel 1 direction confirmed, 1 refuted, 1 not "
            "measured yet (3 claims);") in md
    assert "\nRaw: 2 reproduced, 2 direction confirmed, 1 inconclusive, 2 refuted, 1 not measured yet (8 claims)." in md
    # seven measured claims: six over UAMP's 3 runs, MVCM's level over its 2 episodes
    assert "What the verdicts rest on: 6 claims on 3 runs, 1 claim on 2 episodes." in md


def test_a_level_is_reproduced_inside_the_margin_refuted_outside_and_inconclusive_across_its_end(tmp_path):
    store = _store(tmp_path / "store")
    rows = {r.claim.id: r for r in judge([
        _claim("rmappo-at-0.75", "level", "R_success", ("rmappo",), 0.75),  # every run 0.75: inside 0.75 ± 0.02
        _claim("rmappo-at-0.9", "level", "R_success", ("rmappo",), 0.9),  # 0.75 < 0.88: outside
        _claim("ippo-comfort", "level", "J_acc", ("ippo",), 0.2),  # 0.225 in every run: above 0.2 + 5% = 0.21
        _claim("uamp-speed", "level", "V_avg", ("uamp",), 11.5),  # 11 in every run, inside 11.5 ± 0.575
    ], store, margins=MARGINS, resamples=2000)}
    assert rows["rmappo-at-0.75"].verdict == REPRODUCED and rows["rmappo-at-0.75"].measure.unit == "runs"
    assert rows["rmappo-at-0.9"].verdict == REFUTED
    assert rows["ippo-comfort"].verdict == REFUTED and rows["ippo-comfort"].measure.boundary == "[0.19, 0.21]"
    assert rows["uamp-speed"].verdict == REPRODUCED


def test_a_non_inferiority_margin_confirms_a_tie_and_a_small_loss_that_superiority_cannot(tmp_path):
    store = _store(tmp_path / "store")
    rows = {r.claim.id: r for r in judge([
        # R_success UAMP 1.0 against IPPO 1.0 in every run: a tie, as the paper's 1.000 vs 1.000
        _claim("tie", "ordering", "R_success", ("uamp", "ippo"), (1.0, 1.0), test="non_inferiority"),
        _claim("tie-strict", "ordering", "R_success", ("uamp", "ippo"), (1.0, 1.0)),
        # J_acc UAMP 0.3 against P-DRL 0.29: 0.01 worse (lower is better), inside 5% of 0.29 = 0.0145
        _claim("small-loss", "ordering", "J_acc", ("uamp", "pdrl"), "qualitative", test="non_inferiority"),
        _claim("small-loss-strict", "ordering", "J_acc", ("uamp", "pdrl"), "qualitative"),
        # R_success rMAPPO 0.75 against UAMP 1.0: 0.25 worse, beyond the 0.02
        _claim("big-loss", "ordering", "R_success", ("rmappo", "uamp"), "qualitative", test="non_inferiority"),
    ], store, margins=MARGINS, resamples=2000)}
    assert rows["tie"].verdict == REPRODUCED and rows["tie"].measure.boundary == "-0.02"
    assert rows["tie-strict"].verdict == INCONCLUSIVE  # strict superiority can never confirm a tie
    small = rows["small-loss"]
    assert small.measure.value == pytest.approx(0.01) and small.measure.boundary == "+0.0145"
    assert small.verdict == REPRODUCED and rows["small-loss-strict"].verdict == REFUTED
    assert rows["big-loss"].verdict == REFUTED


def test_a_seed_heavy_case_the_pooled_interval_settles_and_the_run_level_one_does_not(tmp_path):
    # 3 runs of 20 episodes each: two runs 1.0 faster than MVCM on every episode, one 0.5 slower. Over the 60
    # (seed, episode) pairs the mean +0.5 is far from 0 (the pooled interval excludes it); over runs, a resample
    # draws run 3 three times with probability 1/27 (-0.5) and twice with 6/27 (0.0): P(<= 0) = 7/27, so the
    # percentile interval is [-0.5, +1.0] and the test two-sided p = 2 x 7/27
    mvcm = {0: tuple({"V_avg": 10.0 + 0.01 * k, "T_travel": 30.0, "J_acc": 0.3, "R_success": 1.0} for k in range(20))}
    uamp = {s: tuple({**ep, "V_avg": ep["V_avg"] + d} for ep in mvcm[0]) for s, d in ((0, 1.0), (1, 1.0), (2, -0.5))}
    store = _store(tmp_path / "store", {"mvcm": mvcm, "uamp": uamp})
    row, sized = judge([_claim("faster", "ordering", "V_avg", ("uamp", "mvcm"), "qualitative"),
                        _claim("by-half", "ordering", "V_avg", ("uamp", "mvcm"), (10.5, 10.0))], store, resamples=20000)
    # the paper's +0.5 lies in [-0.5, +1.0], but so does 0: not reproduced, inconclusive
    assert sized.paper_inside is True and sized.verdict == INCONCLUSIVE and sized.holm == INCONCLUSIVE
    got = row.measure
    assert got.pooled.pairs == 60 and got.pooled.low > 0  # the pooled figure would call it confirmed
    assert got.value == pytest.approx(0.5) and (got.low, got.high) == (pytest.approx(-0.5), pytest.approx(1.0))
    assert got.p == pytest.approx(2 * 7 / 27, abs=0.02) and row.verdict == INCONCLUSIVE and got.n == (3,)


def test_holms_step_down_on_a_family_worked_by_hand():
    from uamp.claims.measure import Measure, Row, adjusted
    from uamp.stats import holm

    # p = 0.01, 0.04, 0.03, 0.005 (m = 4): sorted 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06,
    # 0.04 x 1 = 0.04, raised to the running maximum 0.06
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    rows = [Row(_claim(f"c{i}", "ordering", "V_avg", ("uamp", "mvcm"), "qualitative"), outcome,
                Measure(1.0, 0.5, 1.5, "runs", (3,), p, outcome, "0", 0.5, 1.0))
            for i, (p, outcome) in enumerate(((0.01, REPRODUCED), (0.04, REFUTED), (0.03, DIRECTION),
                                              (0.005, REFUTED)))]
    rows.append(Row(_claim("untested", "ordering", "V_avg", ("uamp", "mvcm"), "qualitative"), NOT_MEASURED))
    got = adjusted(rows)
    assert [r.holm for r in got] == [REPRODUCED, INCONCLUSIVE, INCONCLUSIVE, REFUTED, NOT_MEASURED]
    assert [r.verdict for r in got[:4]] == [REPRODUCED, REFUTED, DIRECTION, REFUTED]  # the raw ones stay
    assert got[1].more is not None and got[0].more is None  # what more runs would buy the inconclusive only


def test_what_more_runs_would_buy_from_the_measured_spread():
    from scipy.stats import norm

    from uamp.claims.measure import Measure, more_runs

    # spread 0.1 over 3 runs, interval [-0.05, 0.15] (width 0.2), 0.05 from its boundary: halving the half-width
    # 0.1 to 0.05 takes (z 0.1 / 0.05)^2 runs; deciding takes z 0.1 / sqrt(n) < 0.05; family-wise over 10 claims
    # z is Bonferroni's, Phi^-1(1 - 0.05 / 20)
    z, z10 = norm.ppf(0.975), norm.ppf(1 - 0.05 / 20)
    got = more_runs(Measure(0.05, -0.05, 0.15, "runs", (3,), 0.3, REPRODUCED, "0", 0.1, 0.05), family=10)
    assert (got.halve, got.decide, got.decide_family) == (math.ceil((z * 0.1 / 0.05) ** 2),
                                                          math.ceil((z * 0.1 / 0.05) ** 2), math.ceil((z10 * 2) ** 2))
    assert (got.halve, got.decide_family) == (16, 32)
    # an effect on the boundary is never decided; no spread, nothing to say
    assert more_runs(Measure(0.0, -0.1, 0.1, "runs", (3,), 1.0, REPRODUCED, "0", 0.1, 0.0), family=10).decide is None
    assert more_runs(Measure(0.0, 0.0, 0.0, "runs", (3,), 1.0, REPRODUCED, "0", 0.0, 0.0), family=10) is None


def test_the_bootstrap_tails_and_tests_by_hand():
    import numpy as np

    from uamp.stats import band_test, boundary_test, tail

    dist = np.array([-1.0, 0.0, 1.0, 2.0])
    assert tail(dist, below=0.0) == pytest.approx(3 / 5) and tail(dist, above=0.0) == pytest.approx(4 / 5)
    assert boundary_test(dist, 0.0) == (1.0, 1)  # 2 x 3/5 capped at 1; the lower tail is the smaller
    ones = np.ones(9)
    assert boundary_test(ones, 0.0) == (pytest.approx(0.2), 1) and boundary_test(ones, 2.0) == (pytest.approx(0.2), -1)
    assert band_test(ones, 0.9, 1.1) == (pytest.approx(0.2), True)  # inside: both tails outside are empty
    assert band_test(ones, 1.5, 2.0) == (pytest.approx(0.2), False)  # wholly below the band
    assert band_test(np.array([0.0, 1.0, 2.0, 3.0]), 0.5, 1.5)[0] == 1.0  # straddles: no verdict


def test_the_run_level_interval_is_rliables_stratified_bootstrap_of_the_paired_runs():
    import numpy as np
    from rliable import library, metrics

    from uamp.stats import bootstrap_distribution, percentile_interval, seeded

    a, b = np.array([1.0, 2.0, 3.0, 5.0]), np.array([0.0, 2.5, 1.0, 1.0])
    mine = percentile_interval(bootstrap_distribution(lambda x, y: float(np.mean(x - y)), a, b, resamples=2000,
                                                      seed=3))
    with seeded(3):  # rliable on the per-run differences, with the same draws
        _, ci = library.get_interval_estimates({"s": (a - b)[:, None]},
                                               lambda s: np.array([metrics.aggregate_mean(s)]), reps=2000)
    assert mine == pytest.approx((ci["s"][0][0], ci["s"][1][0]))


def test_a_partial_store_is_measured_on_the_seeds_it_has_and_says_which_cells_are_missing(tmp_path):
    partial = {**EPISODES, "uamp": {s: e for s, e in EPISODES["uamp"].items() if s != 2}}
    rows = judge([_claim("travel", "relative_change", "T_travel", ("uamp", "rmappo"), -34.8)],
                 _store(tmp_path / "store", partial), resamples=1000)
    # runs 0 and 1: UAMP 31 and 30, rMAPPO 41 and 40
    assert rows[0].measure.value == pytest.approx(100 * (61 - 81) / 81) and rows[0].measure.n == (2,)
    assert rows[0].note == "missing in main / 2-Lane: UAMP (1 of 3 cells)" and rows[0].verdict == DIRECTION


def test_one_training_run_gives_no_interval_and_no_verdict(tmp_path):
    alone = {**EPISODES, "uamp": {0: EPISODES["uamp"][0]}}
    (row,) = judge([_claim("travel", "relative_change", "T_travel", ("uamp", "rmappo"), -34.8)],
                   _store(tmp_path / "store", alone), resamples=100)
    assert row.verdict == INCONCLUSIVE and row.measure.n == (1,) and row.measure.p != row.measure.p  # nan
    assert row.note.endswith("1 runs: no interval")


def test_a_gap_change_compares_the_advantage_in_two_conditions_resampled_apart(tmp_path):
    # 3-Lane: UAMP's trips 4 decision steps shorter than rMAPPO's on episode 0 and 6 on episode 1 of every seed
    # (its advantage per run: 5); 2-Lane (EPISODES): 10 shorter in every run. So the advantage shrinks from 10
    # to 5 in every resample of either condition's runs: -5
    lane3 = {"rmappo": EPISODES["rmappo"], "uamp": {
        s: tuple({**ep, "T_travel": ep["T_travel"] - d} for ep, d in zip(EPISODES["rmappo"][s], (4.0, 6.0)))
        for s in (0, 1, 2)}}
    store = _store(_store(tmp_path / "store"), lane3, condition="3-Lane")

    def gap(id_: str, paper: str, to: str, metric: str = "T_travel", methods=("uamp", "rmappo")) -> Claim:
        return Claim(id_, id_, "§4.4", "gap_change", paper, study="main", condition="2-Lane", to=to,
                     metric=metric, methods=methods, profile="paper", test="superiority")

    rows = {r.claim.id: r for r in judge([gap("smaller", "smaller", "3-Lane"), gap("larger", "larger", "3-Lane"),
                                          gap("lag", "smaller", "3-Lane", methods=("rmappo", "uamp")),
                                          gap("speed", "smaller", "3-Lane", metric="V_avg"),
                                          gap("elsewhere", "smaller", "4-Lane")], store, resamples=2000)}
    got = rows["smaller"].measure
    assert got.value == pytest.approx(-5.0) and got.n == (3, 3) and got.units_text == "3 + 3 runs"
    assert got.low == pytest.approx(-5.0) and got.high == pytest.approx(-5.0)
    assert rows["smaller"].verdict == REPRODUCED and rows["larger"].verdict == REFUTED
    assert rows["smaller"].paper_inside is None  # 'smaller' is no number
    # the pooled figure resamples the 12 pairs of both conditions apart, as the reports do
    assert got.pooled.pairs == 12 and -6.0 - 1e-9 <= got.pooled.low < got.pooled.high <= -4.0 + 1e-9
    # rMAPPO's advantage over UAMP is -10 and then -5: it grows by 5 (a lag that shrinks is no smaller advantage)
    assert rows["lag"].measure.value == pytest.approx(5.0) and rows["lag"].verdict == REFUTED
    # V_avg, higher is better: UAMP - rMAPPO is +2 per run on 2-Lane and 0 on 3-Lane: the advantage shrinks by 2
    assert rows["speed"].measure.value == pytest.approx(-2.0) and rows["speed"].verdict == REPRODUCED
    assert rows["elsewhere"].verdict == NOT_MEASURED
    assert rows["elsewhere"].note == "missing in main / 4-Lane: UAMP (3 of 3 cells), rMAPPO (3 of 3 cells)"


def test_the_two_sample_interval_resamples_each_side_on_its_own():
    from uamp.metrics import two_sample_bootstrap_ci95

    nan = float("nan")
    # constant sides: every resample gives the same means, 4 - 10
    assert two_sample_bootstrap_ci95([4.0, 4.0, nan], [10.0, 10.0], resamples=300) == (-6.0, -6.0, -6.0)
    assert two_sample_bootstrap_ci95([3.0], [-5.0]) == (8.0, 8.0, 8.0)  # signed, not sizes
    # [0, 2] has resampled means 0, 1 or 2 (weights 1/4, 1/2, 1/4), against 1: the difference is -1, 0 or +1; its
    # 2.5% and 97.5% quantiles are -1 and +1
    assert two_sample_bootstrap_ci95([0.0, 2.0], [1.0], resamples=4000) == (0.0, -1.0, 1.0)
    # the same sample on both sides: drawn apart, the resampled means differ (by -2, -1, 0, 1 or 2, the ends with
    # weight 1/16 each), so the interval is [-2, 2]; drawn with the same indices every difference would be 0
    assert two_sample_bootstrap_ci95([1.0, 3.0], [1.0, 3.0], resamples=4000) == (0.0, -2.0, 2.0)
    assert all(v != v for v in two_sample_bootstrap_ci95([], [1.0, 2.0]))
    from uamp.stats import bootstrap_distribution, percentile_interval
    import numpy as np

    # rliable's independent bootstrap, the same: [1, 3] against itself spans [-2, 2]
    dist = bootstrap_distribution(lambda x, y: float(np.mean(x) - np.mean(y)), np.array([1.0, 3.0]),
                                  np.array([1.0, 3.0]), independent=True, resamples=4000)
    assert percentile_interval(dist) == (-2.0, 2.0)


def test_the_claims_file_names_existing_studies_conditions_methods_and_metrics():
    parsed = load_claims()
    assert parsed.profile == "paper" and len({c.id for c in parsed.claims}) == len(parsed.claims)
    for c in parsed.claims:
        if c.kind == "untested":
            assert c.reason
            continue
        for name in (c.study, f"{c.study}-freeflow"):  # measured on either traffic
            data = yaml.safe_load((STUDY_FILES / f"{name}.yaml").read_text())  # read here, not by the loader
            labels = [cond["label"] for cond in data["conditions"]]
            assert c.condition in labels and (c.kind != "gap_change" or c.to in set(labels) - {c.condition}), c.id
            assert set(c.methods) <= set(data["methods"]), (c.id, name)
        assert c.metric in T1_COLUMNS and c.profile in yaml.safe_load((STUDY_FILES / "profiles.yaml").read_text())
        assert len(c.methods) == (1 if c.kind == "level" else 2)
    ids = {c.id for c in parsed.claims}
    assert all(x.claim in ids for x in parsed.inconsistencies if x.claim)


def test_the_claims_paper_values_are_the_tables_numbers():
    # the report's copy of the tables agrees with the one typed here
    assert PAPER_MAIN == T1 and PAPER_TRAVEL_JACC == {"density": T2, "styles": T3}
    for c in load_claims().claims:
        if c.kind == "ordering" and isinstance(c.paper, tuple):
            assert c.paper == tuple(_table_value(c.study, c.condition, m, c.metric) for m in c.methods), c.id
        if c.kind == "level":
            assert c.paper == _table_value(c.study, c.condition, c.methods[0], c.metric), c.id


def test_every_percentage_of_the_text_is_checked_against_the_table_with_its_arithmetic():
    parsed = load_claims()
    claims = {c.id: c for c in parsed.claims}
    checked = {x.claim: x for x in parsed.inconsistencies if x.claim and claims[x.claim].kind == "relative_change"}
    assert set(checked) == {c.id for c in parsed.claims if c.kind == "relative_change"}  # all twelve
    assert len(checked) == 12
    for claim_id, x in checked.items():
        c = claims[claim_id]
        a, b = (_table_value(c.study, c.condition, m, c.metric) for m in c.methods)
        pct = 100 * (a - b) / b
        assert f"({a:.3f} - {b:.3f}) / {b:.3f} = {a - b:+.3f}".replace("+", "") in x.arithmetic, claim_id
        assert x.arithmetic.endswith(f"{pct:+.2f}%".lstrip("+") if pct < 0 else f"{pct:+.2f}%"), claim_id
        expected = ("consistent" if round(pct, 1) == c.paper else
                    "rounding" if abs(pct - c.paper) < 0.1 else "inconsistent")
        assert x.verdict == expected, (claim_id, pct, c.paper)
    # the one the text cuts instead of rounding: 0.302 / 0.869 = 34.75%, printed 34.7
    assert checked["rl-4lane-jacc-ippo"].verdict == "rounding"


def test_the_inconsistencies_arithmetic_follows_from_the_tables():
    found = {x.id: x for x in load_claims().inconsistencies}

    def numbers(text: str) -> list[float]:
        return [float(n) for n in re.findall(r"-?\d+\.\d+", text)]

    # the Medium rows of Tables 2 and 3 agree with each other, not with Table 1's 3-Lane column
    assert T2["Medium"] == T3["Medium"]
    medium = [T2["Medium"][m][0] for m in ("mvcm", "rmappo", "uamp")]
    lane3 = [T1[m]["3-Lane"][1] for m in ("mvcm", "rmappo", "uamp")]
    ratios = [round(x / y, 2) for x, y in zip(lane3, medium)]
    assert ratios == [2.34, 3.36, 2.26] and all(r in numbers(found["medium-ttravel-vs-table1"].arithmetic)
                                                 for r in ratios)
    assert f"{T1['mvcm']['3-Lane'][0] * medium[0]:.1f} m" in found["medium-ttravel-vs-table1"].finding  # 218.5 m
    jacc = [round(T1[m]["3-Lane"][2] / T2["Medium"][m][1], 2) for m in ("mvcm", "rmappo", "uamp")]
    assert jacc == [0.42, 0.84, 0.45] and all(r in numbers(found["medium-jacc-vs-table1"].arithmetic) for r in jacc)
    # the order of MVCM and rMAPPO flips between the two: on T_travel and on J_acc
    assert T1["mvcm"]["3-Lane"][1] < T1["rmappo"]["3-Lane"][1] and T2["Medium"]["rmappo"][0] < T2["Medium"]["mvcm"][0]
    assert T1["mvcm"]["3-Lane"][2] < T1["rmappo"]["3-Lane"][2] and T2["Medium"]["rmappo"][1] < T2["Medium"]["mvcm"][1]
    # "all methods achieve a success rate of 1.0" in 2-Lane: three do not
    assert sorted(m for m in T1 if T1[m]["2-Lane"][3] < 1.0) == ["mappo-pis", "pdrl", "rmappo"]
    # "the same success rate" as rMAPPO in 3-Lane: +9.89%
    assert found["same-success-3lane-rmappo"].arithmetic.endswith(
        f"{100 * (T1['uamp']['3-Lane'][3] / T1['rmappo']['3-Lane'][3] - 1):+.2f}%")
    # 4-Lane V_avg: UAMP against each of the others
    text = found["vavg-comparable-4lane"].arithmetic
    for m in ("ippo", "rmappo", "mappo-pis", "mvcm", "pdrl"):
        assert f"{100 * (T1['uamp']['4-Lane'][0] / T1[m]['4-Lane'][0] - 1):+.2f}%".lstrip("+") in text, m
    assert T1["mvcm"]["4-Lane"][0] > T1["uamp"]["4-Lane"][0] and T1["mappo-pis"]["4-Lane"][3] == T1["uamp"]["4-Lane"][3]
    # aggressive traffic: UAMP's trips are longer than rMAPPO's and MVCM's
    text = found["styles-aggressive-ttravel"].arithmetic
    assert f"{100 * (T3['Aggressive']['uamp'][0] / T3['Aggressive']['rmappo'][0] - 1):+.2f}%" in text  # +14.84%
    assert f"{100 * (T3['Aggressive']['uamp'][0] / T3['Aggressive']['mvcm'][0] - 1):+.2f}%" in text  # +7.18%
    # speed times travel time within Table 1, and the span the finding gives
    products = {(m, lane): T1[m][lane][0] * T1[m][lane][1] for m in T1 for lane in T1[m]}
    text = found["table1-speed-vs-time"].arithmetic
    for key in (("mvcm", "2-Lane"), ("uamp", "2-Lane"), ("rmappo", "2-Lane"), ("ippo", "2-Lane"), ("pdrl", "2-Lane"),
                ("mappo-pis", "2-Lane"), ("mvcm", "3-Lane"), ("uamp", "3-Lane"), ("rmappo", "3-Lane"),
                ("uamp", "4-Lane"), ("mappo-pis", "4-Lane")):
        assert f"{products[key]:.1f}" in text, key
    assert f"{min(products.values()):.0f}-{max(products.values()):.0f}" in found["table1-speed-vs-time"].finding
    # density: UAMP against rMAPPO on both metrics, low to high
    text = found["density-stable-jacc"].arithmetic
    for level in ("Low", "Medium", "High"):
        for k in (0, 1):
            assert f"{100 * (T2[level]['uamp'][k] / T2[level]['rmappo'][k] - 1):+.2f}%".lstrip("+") in text, (level, k)
    assert T2["Low"]["rmappo"][1] > T2["Medium"]["rmappo"][1]
    assert f"{T2['Medium']['uamp'][1] / T2['Low']['uamp'][1]:.1f}-fold" in found["density-stable-jacc"].finding
    # styles: how much longer each method's trips get from cautious to aggressive traffic
    text = found["styles-robustness"].arithmetic
    for m in ("uamp", "rmappo", "mvcm"):
        assert f"{100 * (T3['Aggressive'][m][0] / T3['Cautious'][m][0] - 1):+.2f}%" in text, m
    assert f"{T3['Medium']['uamp'][1] / T3['Aggressive']['uamp'][1]:.1f} times" in found["styles-robustness"].finding


def test_the_command_writes_the_table_and_its_json_with_store_profile_and_command(tmp_path):
    store = _store(tmp_path / "store")
    out = tmp_path / "docs" / "claims.md"
    result = CliRunner().invoke(app, ["claims", "--store", str(store), "--out", str(out)])
    assert result.exit_code == 0, result.output
    md, data = out.read_text(), json.loads(out.with_suffix(".json").read_text())
    assert f"Built from the store `{store}`, traffic `calibrated`" in md and "profile `paper`" in md
    assert f"Regenerate: `uamp claims --store {store} --traffic calibrated --out {out}`" in md
    assert "## What the paper itself gets inconsistent" in md
    rows = {c["id"]: c for c in data["claims"]}
    assert len(rows) == len(load_claims().claims) and data["profile"] == "paper"
    assert rows["rl-2lane-ttravel-rmappo"]["verdict"] == DIRECTION  # the synthetic 2-Lane cells above
    assert rows["rl-2lane-ttravel-rmappo"]["verdict_holm"] == DIRECTION
    assert rows["rl-3lane-ttravel-rmappo"]["verdict"] == NOT_MEASURED
    assert rows["abl-efficiency-preserved"]["verdict"] == NOT_TESTED
    assert data["counts"]["raw"][DIRECTION] >= 1 and sum(data["counts"]["holm"].values()) == len(rows)
    claim_lines = [line for line in md.splitlines() if line.startswith("| `") and line.count("`") >= 2]
    rows_md = [line for line in claim_lines if line.split("`")[1] in rows]
    assert len(rows_md) == len(rows) and all(line.count("|") == 15 for line in rows_md)  # 14 cells, no stray pipe
    line = next(line for line in md.splitlines() if line.startswith("| `rl-2lane-ttravel-rmappo`"))
    assert "| superiority vs 0 | -34.8% | -24.8% [" in line and "| 3 runs |" in line
    assert "| **direction confirmed** | **direction confirmed** | no | -24.8% [" in line and "(6 pairs)" in line
    assert "direction confirmed" in result.output and str(out) in result.output


@pytest.mark.parametrize("case", ["no store", "unknown study", "unknown condition", "unknown traffic", "json is a folder",
                                  "gap to itself", "gap without a direction", "gap with a list", "ordering with a to",
                                  "untested with a to", "negative margin", "level without a margin",
                                  "gap as non-inferiority", "previous not json"])
def test_bad_input_is_one_line_naming_it_and_writes_nothing(tmp_path, case):
    store = _store(tmp_path / "store")
    out = tmp_path / "claims.md"
    args = ["claims", "--store", str(store), "--out", str(out)]
    claim = {"id": "a", "text": "t", "where": "§4.2", "kind": "ordering", "study": "main", "condition": "2-Lane",
             "metric": "V_avg", "methods": ["uamp", "mvcm"], "paper": "qualitative"}
    expected = {"no store": "invalid --store=", "unknown study": "invalid claims[0].study='mian': one of main,",
                "unknown condition": "invalid claims[0].condition='5-Lane': a condition of study main: 2-Lane, 3-Lane",
                "unknown traffic": "invalid --traffic='jam': calibrated or freeflow",
                "json is a folder": "claims.json (--out): it is a directory",  # refused before the work
                "gap to itself": "invalid claims[0].to='2-Lane': another condition of study main: 3-Lane, 4-Lane",
                "gap without a direction": "invalid claims[0].paper='shrinks': smaller or larger",
                "gap with a list": "invalid claims[0].paper=[1, 2]: smaller or larger",
                "ordering with a to": "claims[0].to: only a gap_change compares two conditions",
                "untested with a to": "claims[0].to: only a gap_change compares two conditions",
                "negative margin": "invalid margins.V_avg={'abs': -1}: {abs: x} or {rel: x}, a number x >= 0",
                "level without a margin": "claims[0].test: equivalence needs a margin of V_avg in margins",
                "gap as non-inferiority": "invalid claims[0].test='non_inferiority': for a gap_change: superiority",
                "previous not json": "invalid --previous="}[case]
    if case in ("negative margin", "level without a margin", "gap as non-inferiority"):
        data = {"claims": [claim]}
        if case == "negative margin":
            data["margins"] = {"V_avg": {"abs": -1}}
        elif case == "level without a margin":
            claim.update({"kind": "level", "methods": ["mvcm"], "paper": 11.0})
        else:
            claim.update({"kind": "gap_change", "to": "3-Lane", "paper": "smaller", "test": "non_inferiority"})
        (tmp_path / "bad.yaml").write_text(yaml.safe_dump(data))
        args += ["--claims", str(tmp_path / "bad.yaml")]
    elif case == "previous not json":
        (tmp_path / "old.json").write_text("not json")
        args += ["--previous", str(tmp_path / "old.json")]
    elif case.startswith("gap") or case.endswith("with a to"):
        claim.update({"to": "2-Lane" if case == "gap to itself" else "3-Lane"})
        if case.startswith("gap"):
            claim.update({"kind": "gap_change", "paper": {"gap to itself": "smaller", "gap with a list": [1, 2]}.get(
                case, "shrinks")})
        elif case == "untested with a to":
            claim.update({"kind": "untested", "reason": "r"})
        (tmp_path / "bad.yaml").write_text(yaml.safe_dump({"claims": [claim]}))
        args += ["--claims", str(tmp_path / "bad.yaml")]
    elif case == "no store":
        args[2] = str(tmp_path / "nowhere")
    elif case in ("unknown study", "unknown condition"):
        claim.update({"study": "mian"} if case == "unknown study" else {"condition": "5-Lane"})
        (tmp_path / "bad.yaml").write_text(yaml.safe_dump({"claims": [claim]}))
        args += ["--claims", str(tmp_path / "bad.yaml")]
    elif case == "unknown traffic":
        args += ["--traffic", "jam"]
    else:
        out.with_suffix(".json").mkdir()
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert expected in result.output and len(result.output.strip().splitlines()) == 1, result.output
    assert not out.exists() and [p.name for p in tmp_path.iterdir() if p.name.startswith(".claims")] == []


def test_the_claims_are_measured_on_the_free_flow_twins_with_the_same_labels(tmp_path):
    rows = judge(load_claims().claims, _store(tmp_path / "store"), traffic="freeflow", resamples=200)
    # nothing of the twins is in this store (its cells are the calibrated main study's): every row says so
    assert {r.verdict for r in rows} == {NOT_MEASURED, NOT_TESTED}
    assert any(r.note.startswith("missing in main-freeflow / 2-Lane:") for r in rows)


def test_a_written_table_is_complete_even_when_every_cell_is_missing(tmp_path):
    (tmp_path / "empty" / "cells").mkdir(parents=True)
    data = write_claims(tmp_path / "empty", tmp_path / "claims.md", resamples=10)
    assert {c["verdict"] for c in data["claims"]} == {NOT_MEASURED, NOT_TESTED}
    assert data["cells"]["in_store"] == 0 and data["cells"]["of_studies"] > 0


def test_the_relative_change_interval_is_the_2_5_and_97_5_percentiles_of_its_resamples():
    from uamp.metrics import paired_relative_bootstrap_ci95

    # a = 0, 3, 3 against b = 1, 1, 1: a resample's change is (its mean of a) - 1, -1 when it draws the first pair
    # three times (1/27 = 3.7%, more than 2.5% and less than 5%) and +2 when it never does (8/27): so the 2.5%
    # percentile is -1 (a 5% one would be 0) and the 97.5% one is +2
    assert paired_relative_bootstrap_ci95([0.0, 3.0, 3.0], [1.0, 1.0, 1.0], resamples=20000) == (
        pytest.approx(1.0), -1.0, 2.0)


def test_the_relative_change_leaves_out_pairs_with_a_nan_and_has_no_value_over_a_zero_mean():
    from uamp.metrics import paired_relative_bootstrap_ci95

    nan = float("nan")
    # the third pair has no T_travel (no trip arrived): (1 + 2) / 2 = 1.5 against (2 + 2) / 2 = 2, -25%
    assert paired_relative_bootstrap_ci95([1.0, 2.0, nan], [2.0, 2.0, 5.0], resamples=500)[0] == pytest.approx(-0.25)
    assert paired_relative_bootstrap_ci95([3.0], [2.0]) == (0.5, 0.5, 0.5)
    assert all(v != v for v in paired_relative_bootstrap_ci95([1.0, 2.0], [0.0, 0.0]))
