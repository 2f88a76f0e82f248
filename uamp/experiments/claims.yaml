# Every quantitative claim of the paper's results section (§4.2-§4.4), as data: `uamp claims` measures
# each on a results store and writes docs/results/claims.md (uamp/claims/; docs/design.md, "Claims table").
#
# profile            the budget profile of the cells the claims are measured on (a claim may name its own)
# claims[]:
#   id               a unique name
#   text             the claim in words, as the paper makes it
#   where            the paper's section, paragraph and table
#   kind             relative_change: (A - B) / B of the metric, in % (the paper's "reduces by X%")
#                    ordering:        A is better than B on the metric (higher V_avg and R_success, lower
#                                     T_travel and J_acc)
#                    level:           A's value of the metric
#                    gap_change:      A's advantage over B (the mean paired A - B, turned to the metric's
#                                     better side) at `to` minus at `condition`, the two resampled apart
#                    untested:        a claim no interval can settle (`reason` says why)
#   paper            relative_change: the text's percentage, signed (-34.8: A 34.8% below B)
#                    ordering:        [A, B] as the paper's table prints them, or `qualitative` (no table)
#                    level:           the table's value
#                    gap_change:      smaller or larger
#   study, condition the study (uamp/experiments/studies/) and its condition label
#   to               a gap_change's second condition (a label of the same study)
#   metric           V_avg, T_travel, J_acc or R_success
#   methods          [A, B] (level: [A]): rows of the study
#   test             superiority (the default of a percentage, an ordering, a gap change): the effect on the
#                    paper's side of 0; non_inferiority (an ordering: the paper's ties and its "not lower",
#                    "without sacrificing", "comparable"): A not worse than B by more than the metric's margin;
#                    equivalence (always, for a level): our value within the margin of the paper's
# margins            metric -> {abs: x} (in the metric's units) or {rel: x} (a share of B's mean, or of the
#                    paper's level): the largest difference a non-inferiority or equivalence test allows
# inconsistencies[]: what the paper's text and tables say against each other, worked out by hand from
#   Tables 1-3 (T1, T2, T3 below): id, what, where, arithmetic, finding, verdict (consistent: the
#   printed number follows from the table; rounding: within one unit of its last digit; inconsistent;
#   unsupported: nothing in the paper to check it against; doubtful: true as printed but odd), and
#   `claim` where it checks the printed number of a claim above.

profile: paper

# What a tie, a "not lower" and a level allow: 2 points of success, 5% of time, speed or acceleration cost;
# smaller than any effect the paper claims (its smallest: UAMP's 2.0% more success than P-DRL).
margins:
  V_avg: {rel: 0.05}
  T_travel: {rel: 0.05}
  J_acc: {rel: 0.05}
  R_success: {abs: 0.02}

claims:
  # -- §4.2, "Comparison with Rule-Based Method" -------------------------------------------------
  - {id: rule-2lane-success-mvcm, kind: level, study: main, condition: 2-Lane, metric: R_success, methods: [mvcm],
     paper: 1.000, where: "§4.2 rule-based; Table 1",
     text: "MVCM achieves high success rates across all network settings (2-Lane)"}
  - {id: rule-3lane-success-mvcm, kind: level, study: main, condition: 3-Lane, metric: R_success, methods: [mvcm],
     paper: 1.000, where: "§4.2 rule-based; Table 1",
     text: "MVCM achieves high success rates across all network settings (3-Lane)"}
  - {id: rule-4lane-success-mvcm, kind: level, study: main, condition: 4-Lane, metric: R_success, methods: [mvcm],
     paper: 1.000, where: "§4.2 rule-based; Table 1",
     text: "MVCM achieves high success rates across all network settings (4-Lane)"}
  - {id: rule-2lane-vavg-mvcm, kind: ordering, study: main, condition: 2-Lane, metric: V_avg, methods: [uamp, mvcm],
     paper: [15.242, 13.236], where: "§4.2 rule-based; Table 1",
     text: "MVCM drives slower than UAMP (2-Lane)"}
  - {id: rule-3lane-vavg-mvcm, kind: ordering, study: main, condition: 3-Lane, metric: V_avg, methods: [uamp, mvcm],
     paper: [17.472, 14.739], where: "§4.2 rule-based; Table 1",
     text: "MVCM drives slower than UAMP (3-Lane)"}
  - {id: rule-4lane-vavg-mvcm, kind: ordering, study: main, condition: 4-Lane, metric: V_avg, methods: [uamp, mvcm],
     paper: [20.286, 20.529], where: "§4.2 rule-based; Table 1",
     text: "MVCM drives slower than UAMP (4-Lane)"}
  - {id: rule-2lane-jacc-mvcm, kind: ordering, study: main, condition: 2-Lane, metric: J_acc, methods: [uamp, mvcm],
     paper: [0.143, 0.551], where: "§4.2 rule-based; Table 1",
     text: "MVCM has noticeably higher acceleration fluctuations than UAMP (2-Lane)"}
  - {id: rule-3lane-jacc-mvcm, kind: ordering, study: main, condition: 3-Lane, metric: J_acc, methods: [uamp, mvcm],
     paper: [0.203, 0.368], where: "§4.2 rule-based; Table 1",
     text: "MVCM has noticeably higher acceleration fluctuations than UAMP (3-Lane)"}
  - {id: rule-4lane-jacc-mvcm, kind: ordering, study: main, condition: 4-Lane, metric: J_acc, methods: [uamp, mvcm],
     paper: [0.567, 0.617], where: "§4.2 rule-based; Table 1",
     text: "MVCM has noticeably higher acceleration fluctuations than UAMP (4-Lane)"}
  - {id: rule-2lane-success-uamp-mvcm, kind: ordering, test: non_inferiority, study: main, condition: 2-Lane, metric: R_success,
     methods: [uamp, mvcm], paper: [1.000, 1.000], where: "§4.2 rule-based; Table 1",
     text: "UAMP's uncertainty-aware values bring improved safety over MVCM (2-Lane)"}
  - {id: rule-3lane-success-uamp-mvcm, kind: ordering, test: non_inferiority, study: main, condition: 3-Lane, metric: R_success,
     methods: [uamp, mvcm], paper: [1.000, 1.000], where: "§4.2 rule-based; Table 1",
     text: "UAMP's uncertainty-aware values bring improved safety over MVCM (3-Lane)"}
  - {id: rule-4lane-success-uamp-mvcm, kind: ordering, test: non_inferiority, study: main, condition: 4-Lane, metric: R_success,
     methods: [uamp, mvcm], paper: [1.000, 1.000], where: "§4.2 rule-based; Table 1",
     text: "UAMP's uncertainty-aware values bring improved safety over MVCM (4-Lane)"}
  - {id: rule-2lane-ttravel-mvcm, kind: ordering, test: non_inferiority, study: main, condition: 2-Lane, metric: T_travel,
     methods: [uamp, mvcm], paper: [38.400, 38.400], where: "§4.2 rule-based; Table 1",
     text: "UAMP does not sacrifice efficiency to MVCM: its trips are shorter (2-Lane)"}
  - {id: rule-3lane-ttravel-mvcm, kind: ordering, test: non_inferiority, study: main, condition: 3-Lane, metric: T_travel,
     methods: [uamp, mvcm], paper: [31.600, 34.700], where: "§4.2 rule-based; Table 1",
     text: "UAMP does not sacrifice efficiency to MVCM: its trips are shorter (3-Lane)"}
  - {id: rule-4lane-ttravel-mvcm, kind: ordering, test: non_inferiority, study: main, condition: 4-Lane, metric: T_travel,
     methods: [uamp, mvcm], paper: [21.300, 25.500], where: "§4.2 rule-based; Table 1",
     text: "UAMP does not sacrifice efficiency to MVCM: its trips are shorter (4-Lane)"}

  # -- §4.2, "Comparison with RL-Based Methods" ---------------------------------------------------
  - {id: rl-2lane-ttravel-rmappo, kind: relative_change, study: main, condition: 2-Lane, metric: T_travel,
     methods: [uamp, rmappo], paper: -34.8, where: "§4.2 RL-based; Table 1",
     text: "UAMP reduces the average travel time by 34.8% compared to rMAPPO in 2-Lane"}
  - {id: rl-3lane-ttravel-rmappo, kind: relative_change, study: main, condition: 3-Lane, metric: T_travel,
     methods: [uamp, rmappo], paper: -36.0, where: "§4.2 RL-based; Table 1",
     text: "UAMP shortens travel time by 36.0% relative to rMAPPO in 3-Lane"}
  - {id: rl-2lane-jacc-ippo, kind: relative_change, study: main, condition: 2-Lane, metric: J_acc,
     methods: [uamp, ippo], paper: -41.2, where: "§4.2 RL-based; Table 1",
     text: "UAMP reduces the acceleration cost by 41.2% compared to IPPO in 2-Lane"}
  - {id: rl-4lane-jacc-ippo, kind: relative_change, study: main, condition: 4-Lane, metric: J_acc,
     methods: [uamp, ippo], paper: -34.7, where: "§4.2 RL-based; Table 1",
     text: "UAMP reduces the acceleration cost by 34.7% compared to IPPO in 4-Lane"}
  - {id: rl-4lane-ttravel-rmappo, kind: ordering, study: main, condition: 4-Lane, metric: T_travel,
     methods: [uamp, rmappo], paper: [21.300, 24.400], where: "§4.2 RL-based; Table 1",
     text: "RL-based methods take substantially longer to reach the destination (rMAPPO, 4-Lane)"}
  - {id: rl-2lane-ttravel-ippo, kind: ordering, study: main, condition: 2-Lane, metric: T_travel,
     methods: [uamp, ippo], paper: [38.400, 41.200], where: "§4.2 RL-based; Table 1",
     text: "RL-based methods take substantially longer to reach the destination (IPPO, 2-Lane)"}
  - {id: rl-3lane-ttravel-ippo, kind: ordering, study: main, condition: 3-Lane, metric: T_travel,
     methods: [uamp, ippo], paper: [31.600, 45.400], where: "§4.2 RL-based; Table 1",
     text: "RL-based methods take substantially longer to reach the destination (IPPO, 3-Lane)"}
  - {id: rl-4lane-ttravel-ippo, kind: ordering, study: main, condition: 4-Lane, metric: T_travel,
     methods: [uamp, ippo], paper: [21.300, 23.500], where: "§4.2 RL-based; Table 1",
     text: "RL-based methods take substantially longer to reach the destination (IPPO, 4-Lane)"}
  - {id: rl-2lane-success-rmappo, kind: ordering, test: non_inferiority, study: main, condition: 2-Lane, metric: R_success,
     methods: [uamp, rmappo], paper: [1.000, 0.850], where: "§4.2 RL-based; Table 1",
     text: "UAMP shortens rMAPPO's trips at no loss of success: its success rate is not lower (2-Lane)"}
  - {id: rl-3lane-success-rmappo, kind: ordering, test: non_inferiority, study: main, condition: 3-Lane, metric: R_success,
     methods: [uamp, rmappo], paper: [1.000, 0.910], where: "§4.2 RL-based; Table 1",
     text: "UAMP shortens rMAPPO's trips at no loss of success: its success rate is not lower (3-Lane)"}
  - {id: rl-3lane-jacc-ippo, kind: ordering, study: main, condition: 3-Lane, metric: J_acc,
     methods: [uamp, ippo], paper: [0.203, 0.306], where: "§4.2 RL-based; Table 1",
     text: "In ride comfort UAMP demonstrates consistent improvements over IPPO (3-Lane)"}
  - {id: rl-2lane-jacc-rmappo, kind: ordering, study: main, condition: 2-Lane, metric: J_acc,
     methods: [uamp, rmappo], paper: [0.143, 0.299], where: "§4.2 RL-based; Table 1",
     text: "In ride comfort UAMP demonstrates consistent improvements over rMAPPO (2-Lane)"}
  - {id: rl-3lane-jacc-rmappo, kind: ordering, study: main, condition: 3-Lane, metric: J_acc,
     methods: [uamp, rmappo], paper: [0.203, 0.658], where: "§4.2 RL-based; Table 1",
     text: "In ride comfort UAMP demonstrates consistent improvements over rMAPPO (3-Lane)"}
  - {id: rl-4lane-jacc-rmappo, kind: ordering, study: main, condition: 4-Lane, metric: J_acc,
     methods: [uamp, rmappo], paper: [0.567, 0.855], where: "§4.2 RL-based; Table 1",
     text: "In ride comfort UAMP demonstrates consistent improvements over rMAPPO (4-Lane)"}
  # "UAMP maintains comparable or higher average speed across all configurations": against each learned
  # baseline in each configuration, not slower by more than the V_avg margin
  - {id: rl-vavg-comparable-2lane-rmappo, kind: ordering, test: non_inferiority, study: main, condition: 2-Lane,
     metric: V_avg, methods: [uamp, rmappo], paper: [15.242, 7.993],
     where: "§4.2 RL-based and prediction-based; Table 1",
     text: "UAMP maintains comparable or higher average speed than rMAPPO (2-Lane)"}
  - {id: rl-vavg-comparable-2lane-ippo, kind: ordering, test: non_inferiority, study: main, condition: 2-Lane,
     metric: V_avg, methods: [uamp, ippo], paper: [15.242, 14.514],
     where: "§4.2 RL-based and prediction-based; Table 1",
     text: "UAMP maintains comparable or higher average speed than IPPO (2-Lane)"}
  - {id: rl-vavg-comparable-2lane-pdrl, kind: ordering, test: non_inferiority, study: main, condition: 2-Lane,
     metric: V_avg, methods: [uamp, pdrl], paper: [15.242, 11.894],
     where: "§4.2 RL-based and prediction-based; Table 1",
     text: "UAMP maintains comparable or higher average speed than P-DRL (2-Lane)"}
  - {id: rl-vavg-comparable-2lane-mappo-pis, kind: ordering, test: non_inferiority, study: main, condition: 2-Lane,
     metric: V_avg, methods: [uamp, mappo-pis], paper: [15.242, 11.840],
     where: "§4.2 RL-based and prediction-based; Table 1",
     text: "UAMP maintains comparable or higher average speed than MAPPO-PIS (2-Lane)"}
  - {id: rl-vavg-comparable-3lane-rmappo, kind: ordering, test: non_inferiority, study: main, condition: 3-Lane,
     metric: V_avg, methods: [uamp, rmappo], paper: [17.472, 15.135],
     where: "§4.2 RL-based and prediction-based; Table 1",
     text: "UAMP maintains comparable or higher average speed than rMAPPO (3-Lane)"}
  - {id: rl-vavg-comparable-3lane-ippo, kind: ordering, test: non_inferiority, study: main, condition: 3-Lane,
     metric: V_avg, methods: [uamp, ippo], paper: [17.472, 13.373],
     where: "§4.2 RL-based and prediction-based; Table 1",
     text: "UAMP maintains comparable or higher average speed than IPPO (3-Lane)"}
  - {id: rl-vavg-comparable-3lane-pdrl, kind: ordering, test: non_inferiority, study: main, condition: 3-Lane,
     metric: V_avg, methods: [uamp, pdrl], paper: [17.472, 14.505],
     where: "§4.2 RL-based and prediction-based; Table 1",
     text: "UAMP maintains comparable or higher average speed than P-DRL (3-Lane)"}
  - {id: rl-vavg-comparable-3lane-mappo-pis, kind: ordering, test: non_inferiority, study: main, condition: 3-Lane,
     metric: V_avg, methods: [uamp, mappo-pis], paper: [17.472, 12.301],
     where: "§4.2 RL-based and prediction-based; Table 1",
     text: "UAMP maintains comparable or higher average speed than MAPPO-PIS (3-Lane)"}
  - {id: rl-vavg-comparable-4lane-rmappo, kind: ordering, test: non_inferiority, study: main, condition: 4-Lane,
     metric: V_avg, methods: [uamp, rmappo], paper: [20.286, 21.443],
     where: "§4.2 RL-based and prediction-based; Table 1",
     text: "UAMP maintains comparable or higher average speed than rMAPPO (4-Lane)"}
  - {id: rl-vavg-comparable-4lane-ippo, kind: ordering, test: non_inferiority, study: main, condition: 4-Lane,
     metric: V_avg, methods: [uamp, ippo], paper: [20.286, 22.579],
     where: "§4.2 RL-based and prediction-based; Table 1",
     text: "UAMP maintains comparable or higher average speed than IPPO (4-Lane)"}
  - {id: rl-vavg-comparable-4lane-pdrl, kind: ordering, test: non_inferiority, study: main, condition: 4-Lane,
     metric: V_avg, methods: [uamp, pdrl], paper: [20.286, 18.955],
     where: "§4.2 RL-based and prediction-based; Table 1",
     text: "UAMP maintains comparable or higher average speed than P-DRL (4-Lane)"}
  - {id: rl-vavg-comparable-4lane-mappo-pis, kind: ordering, test: non_inferiority, study: main, condition: 4-Lane,
     metric: V_avg, methods: [uamp, mappo-pis], paper: [20.286, 20.623],
     where: "§4.2 RL-based and prediction-based; Table 1",
     text: "UAMP maintains comparable or higher average speed than MAPPO-PIS (4-Lane)"}

  # -- §4.2, "Comparison with Deterministic Prediction-Based RL Methods" ---------------------------
  - {id: pred-2lane-success-pdrl, kind: relative_change, study: main, condition: 2-Lane, metric: R_success,
     methods: [uamp, pdrl], paper: 6.4, where: "§4.2 prediction-based; Table 1",
     text: "UAMP improves the success rate by 6.4% over P-DRL in 2-Lane"}
  - {id: pred-2lane-success-mappo-pis, kind: relative_change, study: main, condition: 2-Lane, metric: R_success,
     methods: [uamp, mappo-pis], paper: 9.9, where: "§4.2 prediction-based; Table 1",
     text: "UAMP improves the success rate by 9.9% over MAPPO-PIS in 2-Lane"}
  - {id: pred-3lane-success-pdrl, kind: relative_change, study: main, condition: 3-Lane, metric: R_success,
     methods: [uamp, pdrl], paper: 2.0, where: "§4.2 prediction-based; Table 1",
     text: "UAMP maintains a 2.0% higher success rate than P-DRL in 3-Lane"}
  - {id: pred-4lane-success-pdrl, kind: relative_change, study: main, condition: 4-Lane, metric: R_success,
     methods: [uamp, pdrl], paper: 2.0, where: "§4.2 prediction-based; Table 1",
     text: "UAMP maintains a 2.0% higher success rate than P-DRL in 4-Lane"}
  - {id: pred-3lane-success-mappo-pis, kind: ordering, study: main, condition: 3-Lane, metric: R_success,
     methods: [uamp, mappo-pis], paper: [1.000, 0.960], where: "§4.2 prediction-based; Table 1",
     text: "UAMP consistently achieves higher success rates than MAPPO-PIS (3-Lane)"}
  - {id: pred-4lane-success-mappo-pis, kind: ordering, test: non_inferiority, study: main, condition: 4-Lane, metric: R_success,
     methods: [uamp, mappo-pis], paper: [1.000, 1.000], where: "§4.2 prediction-based; Table 1",
     text: "UAMP consistently achieves higher success rates than MAPPO-PIS (4-Lane)"}
  - {id: pred-2lane-jacc-pdrl, kind: relative_change, study: main, condition: 2-Lane, metric: J_acc,
     methods: [uamp, pdrl], paper: -72.3, where: "§4.2 prediction-based; Table 1",
     text: "UAMP reduces the acceleration cost by 72.3% compared to P-DRL in 2-Lane"}
  - {id: pred-4lane-jacc-pdrl, kind: relative_change, study: main, condition: 4-Lane, metric: J_acc,
     methods: [uamp, pdrl], paper: -31.9, where: "§4.2 prediction-based; Table 1",
     text: "UAMP reduces the acceleration cost by 31.9% compared to P-DRL in 4-Lane"}
  - {id: pred-3lane-jacc-pdrl, kind: ordering, study: main, condition: 3-Lane, metric: J_acc,
     methods: [uamp, pdrl], paper: [0.203, 0.273], where: "§4.2 prediction-based; Table 1",
     text: "Deterministic predictions degrade ride comfort: UAMP's acceleration cost is below P-DRL's (3-Lane)"}
  - {id: pred-2lane-jacc-mappo-pis, kind: ordering, study: main, condition: 2-Lane, metric: J_acc,
     methods: [uamp, mappo-pis], paper: [0.143, 0.422], where: "§4.2 prediction-based; Table 1",
     text: "UAMP consistently achieves a lower acceleration cost than MAPPO-PIS (2-Lane)"}
  - {id: pred-3lane-jacc-mappo-pis, kind: ordering, study: main, condition: 3-Lane, metric: J_acc,
     methods: [uamp, mappo-pis], paper: [0.203, 0.209], where: "§4.2 prediction-based; Table 1",
     text: "UAMP consistently achieves a lower acceleration cost than MAPPO-PIS (3-Lane)"}
  - {id: pred-4lane-jacc-mappo-pis, kind: ordering, study: main, condition: 4-Lane, metric: J_acc,
     methods: [uamp, mappo-pis], paper: [0.567, 0.632], where: "§4.2 prediction-based; Table 1",
     text: "UAMP consistently achieves a lower acceleration cost than MAPPO-PIS (4-Lane)"}

  # -- §4.3, ablation. Read as: intent prediction (UAMP against UAMP w/o intent, both with UCVL) brings
  # speed and shorter trips; accounting for its uncertainty (UAMP against UAMP w/o UCVL, both with
  # intents) brings success and comfort. The figure it cites has no image: no numbers.
  - {id: abl-2lane-vavg-intent, kind: ordering, study: ablation, condition: 2-Lane, metric: V_avg,
     methods: [uamp, uamp-no-intent], paper: qualitative, where: "§4.3; figure without data",
     text: "Intent prediction leads to higher driving speeds (2-Lane)"}
  - {id: abl-3lane-vavg-intent, kind: ordering, study: ablation, condition: 3-Lane, metric: V_avg,
     methods: [uamp, uamp-no-intent], paper: qualitative, where: "§4.3; figure without data",
     text: "Intent prediction leads to higher driving speeds (3-Lane)"}
  - {id: abl-4lane-vavg-intent, kind: ordering, study: ablation, condition: 4-Lane, metric: V_avg,
     methods: [uamp, uamp-no-intent], paper: qualitative, where: "§4.3; figure without data",
     text: "Intent prediction leads to higher driving speeds (4-Lane)"}
  - {id: abl-2lane-ttravel-intent, kind: ordering, study: ablation, condition: 2-Lane, metric: T_travel,
     methods: [uamp, uamp-no-intent], paper: qualitative, where: "§4.3; figure without data",
     text: "Intent prediction leads to shorter arrival times (2-Lane)"}
  - {id: abl-3lane-ttravel-intent, kind: ordering, study: ablation, condition: 3-Lane, metric: T_travel,
     methods: [uamp, uamp-no-intent], paper: qualitative, where: "§4.3; figure without data",
     text: "Intent prediction leads to shorter arrival times (3-Lane)"}
  - {id: abl-4lane-ttravel-intent, kind: ordering, study: ablation, condition: 4-Lane, metric: T_travel,
     methods: [uamp, uamp-no-intent], paper: qualitative, where: "§4.3; figure without data",
     text: "Intent prediction leads to shorter arrival times (4-Lane)"}
  - {id: abl-2lane-success-ucvl, kind: ordering, study: ablation, condition: 2-Lane, metric: R_success,
     methods: [uamp, uamp-no-ucvl], paper: qualitative, where: "§4.3; figure without data",
     text: "Considering prediction uncertainty (UCVL) significantly reduces collisions (2-Lane)"}
  - {id: abl-3lane-success-ucvl, kind: ordering, study: ablation, condition: 3-Lane, metric: R_success,
     methods: [uamp, uamp-no-ucvl], paper: qualitative, where: "§4.3; figure without data",
     text: "Considering prediction uncertainty (UCVL) significantly reduces collisions (3-Lane)"}
  - {id: abl-4lane-success-ucvl, kind: ordering, study: ablation, condition: 4-Lane, metric: R_success,
     methods: [uamp, uamp-no-ucvl], paper: qualitative, where: "§4.3; figure without data",
     text: "Considering prediction uncertainty (UCVL) significantly reduces collisions (4-Lane)"}
  - {id: abl-2lane-jacc-ucvl, kind: ordering, study: ablation, condition: 2-Lane, metric: J_acc,
     methods: [uamp, uamp-no-ucvl], paper: qualitative, where: "§4.3; figure without data",
     text: "Considering prediction uncertainty (UCVL) improves driving comfort (2-Lane)"}
  - {id: abl-3lane-jacc-ucvl, kind: ordering, study: ablation, condition: 3-Lane, metric: J_acc,
     methods: [uamp, uamp-no-ucvl], paper: qualitative, where: "§4.3; figure without data",
     text: "Considering prediction uncertainty (UCVL) improves driving comfort (3-Lane)"}
  - {id: abl-4lane-jacc-ucvl, kind: ordering, study: ablation, condition: 4-Lane, metric: J_acc,
     methods: [uamp, uamp-no-ucvl], paper: qualitative, where: "§4.3; figure without data",
     text: "Considering prediction uncertainty (UCVL) improves driving comfort (4-Lane)"}
  # "when prediction uncertainty is ignored, this efficiency gain is accompanied by a decrease in the proportion
  # of successfully arrived vehicles and a noticeable degradation in driving comfort": intents without their
  # uncertainty (UAMP w/o UCVL) against no intents (UAMP w/o intent)
  - {id: abl-2lane-vavg-ignored, kind: ordering, study: ablation, condition: 2-Lane, metric: V_avg,
     methods: [uamp-no-ucvl, uamp-no-intent], paper: qualitative, where: "§4.3; figure without data",
     text: "Intents whose uncertainty is ignored still bring higher speeds (w/o UCVL against w/o intent, 2-Lane)"}
  - {id: abl-3lane-vavg-ignored, kind: ordering, study: ablation, condition: 3-Lane, metric: V_avg,
     methods: [uamp-no-ucvl, uamp-no-intent], paper: qualitative, where: "§4.3; figure without data",
     text: "Intents whose uncertainty is ignored still bring higher speeds (w/o UCVL against w/o intent, 3-Lane)"}
  - {id: abl-4lane-vavg-ignored, kind: ordering, study: ablation, condition: 4-Lane, metric: V_avg,
     methods: [uamp-no-ucvl, uamp-no-intent], paper: qualitative, where: "§4.3; figure without data",
     text: "Intents whose uncertainty is ignored still bring higher speeds (w/o UCVL against w/o intent, 4-Lane)"}
  - {id: abl-2lane-success-ignored, kind: ordering, study: ablation, condition: 2-Lane, metric: R_success,
     methods: [uamp-no-intent, uamp-no-ucvl], paper: qualitative, where: "§4.3; figure without data",
     text: "Ignoring prediction uncertainty decreases the share of arrived vehicles (w/o intent against w/o UCVL, 2-Lane)"}
  - {id: abl-3lane-success-ignored, kind: ordering, study: ablation, condition: 3-Lane, metric: R_success,
     methods: [uamp-no-intent, uamp-no-ucvl], paper: qualitative, where: "§4.3; figure without data",
     text: "Ignoring prediction uncertainty decreases the share of arrived vehicles (w/o intent against w/o UCVL, 3-Lane)"}
  - {id: abl-4lane-success-ignored, kind: ordering, study: ablation, condition: 4-Lane, metric: R_success,
     methods: [uamp-no-intent, uamp-no-ucvl], paper: qualitative, where: "§4.3; figure without data",
     text: "Ignoring prediction uncertainty decreases the share of arrived vehicles (w/o intent against w/o UCVL, 4-Lane)"}
  - {id: abl-2lane-jacc-ignored, kind: ordering, study: ablation, condition: 2-Lane, metric: J_acc,
     methods: [uamp-no-intent, uamp-no-ucvl], paper: qualitative, where: "§4.3; figure without data",
     text: "Ignoring prediction uncertainty degrades driving comfort (w/o intent against w/o UCVL, 2-Lane)"}
  - {id: abl-3lane-jacc-ignored, kind: ordering, study: ablation, condition: 3-Lane, metric: J_acc,
     methods: [uamp-no-intent, uamp-no-ucvl], paper: qualitative, where: "§4.3; figure without data",
     text: "Ignoring prediction uncertainty degrades driving comfort (w/o intent against w/o UCVL, 3-Lane)"}
  - {id: abl-4lane-jacc-ignored, kind: ordering, study: ablation, condition: 4-Lane, metric: J_acc,
     methods: [uamp-no-intent, uamp-no-ucvl], paper: qualitative, where: "§4.3; figure without data",
     text: "Ignoring prediction uncertainty degrades driving comfort (w/o intent against w/o UCVL, 4-Lane)"}
  - {id: abl-efficiency-preserved, kind: untested, paper: qualitative, where: "§4.3; figure without data",
     text: "When prediction uncertainty is considered, UAMP largely preserves the efficiency benefits of intention prediction",
     reason: "'largely' names no margin, so no interval can refute it; the ablation report pairs UAMP with UAMP w/o UCVL
       on V_avg and T_travel"}

  # -- §4.4, "Impact of Traffic Density" (Table 2): "UAMP consistently outperforms rMAPPO and MVCM across
  # low, medium, and high density scenarios", on the table's two metrics
  - {id: dens-low-ttravel-rmappo, kind: ordering, study: density, condition: Low, metric: T_travel,
     methods: [uamp, rmappo], paper: [15.500, 15.80], where: "§4.4 density; Table 2",
     text: "UAMP outperforms rMAPPO on travel time at low density"}
  - {id: dens-low-ttravel-mvcm, kind: ordering, study: density, condition: Low, metric: T_travel,
     methods: [uamp, mvcm], paper: [15.500, 18.220], where: "§4.4 density; Table 2",
     text: "UAMP outperforms MVCM on travel time at low density"}
  - {id: dens-low-jacc-rmappo, kind: ordering, study: density, condition: Low, metric: J_acc,
     methods: [uamp, rmappo], paper: [0.099, 0.982], where: "§4.4 density; Table 2",
     text: "UAMP outperforms rMAPPO on acceleration cost at low density"}
  - {id: dens-low-jacc-mvcm, kind: ordering, study: density, condition: Low, metric: J_acc,
     methods: [uamp, mvcm], paper: [0.099, 0.668], where: "§4.4 density; Table 2",
     text: "UAMP outperforms MVCM on acceleration cost at low density"}
  - {id: dens-medium-ttravel-rmappo, kind: ordering, study: density, condition: Medium, metric: T_travel,
     methods: [uamp, rmappo], paper: [14.000, 14.70], where: "§4.4 density; Table 2",
     text: "UAMP outperforms rMAPPO on travel time at medium density"}
  - {id: dens-medium-ttravel-mvcm, kind: ordering, study: density, condition: Medium, metric: T_travel,
     methods: [uamp, mvcm], paper: [14.000, 14.827], where: "§4.4 density; Table 2",
     text: "UAMP outperforms MVCM on travel time at medium density"}
  - {id: dens-medium-jacc-rmappo, kind: ordering, study: density, condition: Medium, metric: J_acc,
     methods: [uamp, rmappo], paper: [0.454, 0.787], where: "§4.4 density; Table 2",
     text: "UAMP outperforms rMAPPO on acceleration cost at medium density"}
  - {id: dens-medium-jacc-mvcm, kind: ordering, study: density, condition: Medium, metric: J_acc,
     methods: [uamp, mvcm], paper: [0.454, 0.885], where: "§4.4 density; Table 2",
     text: "UAMP outperforms MVCM on acceleration cost at medium density"}
  - {id: dens-high-ttravel-rmappo, kind: relative_change, study: density, condition: High, metric: T_travel,
     methods: [uamp, rmappo], paper: -10.9, where: "§4.4 density; Table 2",
     text: "In high-density traffic UAMP reduces travel time by about 10.9% relative to rMAPPO"}
  - {id: dens-high-ttravel-mvcm, kind: ordering, study: density, condition: High, metric: T_travel,
     methods: [uamp, mvcm], paper: [19.500, 22.300], where: "§4.4 density; Table 2",
     text: "UAMP outperforms MVCM on travel time at high density"}
  - {id: dens-high-jacc-rmappo, kind: relative_change, study: density, condition: High, metric: J_acc,
     methods: [uamp, rmappo], paper: -23.6, where: "§4.4 density; Table 2",
     text: "In high-density traffic UAMP lowers the acceleration cost by about 23.6% relative to rMAPPO"}
  - {id: dens-high-jacc-mvcm, kind: ordering, study: density, condition: High, metric: J_acc,
     methods: [uamp, mvcm], paper: [0.399, 0.897], where: "§4.4 density; Table 2",
     text: "UAMP outperforms MVCM on acceleration cost at high density"}
  - {id: dens-stable, kind: untested, paper: qualitative, where: "§4.4 density; Table 2",
     text: "Explicitly modeling intent uncertainty enables UAMP to remain stable as interaction complexity increases",
     reason: "'stable' names no quantity, and the densities are different traffic, so there are no pairs to resample;
       compare the density report's rows (the paper's own Table 2 is checked below, density-stable-jacc)"}

  # -- §4.4, "Impact of Autonomous Vehicles Penetration" (a figure without data)
  - {id: pen-5-ttravel-rmappo, kind: ordering, study: penetration, condition: 5 AVs, metric: T_travel,
     methods: [uamp, rmappo], paper: qualitative, where: "§4.4 penetration; figure without data",
     text: "At low penetration UAMP achieves a shorter travel time than rMAPPO"}
  - {id: pen-5-jacc-rmappo, kind: ordering, study: penetration, condition: 5 AVs, metric: J_acc,
     methods: [uamp, rmappo], paper: qualitative, where: "§4.4 penetration; figure without data",
     text: "At low penetration UAMP achieves a lower acceleration cost than rMAPPO"}
  - {id: pen-10-jacc-rmappo, kind: ordering, study: penetration, condition: 10 AVs, metric: J_acc,
     methods: [uamp, rmappo], paper: qualitative, where: "§4.4 penetration; figure without data",
     text: "As penetration increases UAMP consistently maintains a lower acceleration cost than rMAPPO (10 AVs)"}
  - {id: pen-20-jacc-rmappo, kind: ordering, study: penetration, condition: 20 AVs, metric: J_acc,
     methods: [uamp, rmappo], paper: qualitative, where: "§4.4 penetration; figure without data",
     text: "As penetration increases UAMP consistently maintains a lower acceleration cost than rMAPPO (20 AVs)"}
  - {id: pen-ttravel-gap-shrinks, kind: gap_change, study: penetration, condition: 5 AVs, to: 20 AVs,
     metric: T_travel, methods: [uamp, rmappo], paper: smaller, where: "§4.4 penetration; figure without data",
     text: "As penetration increases, the gap in travel time (UAMP against rMAPPO) becomes smaller"}

  # -- §4.4, "Impact of Human Driving Style Distribution" (Table 3)
  - {id: sty-aggressive-ttravel-rmappo, kind: ordering, study: styles, condition: Aggressive, metric: T_travel,
     methods: [rmappo, uamp], paper: [18.200, 20.900], where: "§4.4 styles; Table 3",
     text: "In aggressive traffic UAMP exhibits a longer travel time than rMAPPO"}
  - {id: sty-aggressive-ttravel-mvcm, kind: ordering, study: styles, condition: Aggressive, metric: T_travel,
     methods: [mvcm, uamp], paper: [19.500, 20.900], where: "§4.4 styles; Table 3",
     text: "In aggressive traffic UAMP exhibits a longer travel time than MVCM"}
  - {id: sty-aggressive-jacc-rmappo, kind: ordering, study: styles, condition: Aggressive, metric: J_acc,
     methods: [uamp, rmappo], paper: [0.174, 0.762], where: "§4.4 styles; Table 3",
     text: "In aggressive traffic UAMP achieves a substantially lower acceleration cost than rMAPPO"}
  - {id: sty-aggressive-jacc-mvcm, kind: ordering, study: styles, condition: Aggressive, metric: J_acc,
     methods: [uamp, mvcm], paper: [0.174, 1.042], where: "§4.4 styles; Table 3",
     text: "In aggressive traffic UAMP achieves a substantially lower acceleration cost than MVCM"}

  # -- §4.4, "Overall, across all scenarios, UAMP exhibits superior robustness in terms of safety and ride
  # comfort": comfort on every table (the rows above and these), safety in every condition (no table
  # prints it). The medium settings (Medium, 10 AVs) are the main study's 3-Lane cells, covered above.
  - {id: all-cautious-jacc-rmappo, kind: ordering, study: styles, condition: Cautious, metric: J_acc,
     methods: [uamp, rmappo], paper: [0.164, 0.819], where: "§4.4 overall; Table 3",
     text: "Across all scenarios UAMP has superior ride comfort to rMAPPO (cautious traffic)"}
  - {id: all-cautious-jacc-mvcm, kind: ordering, study: styles, condition: Cautious, metric: J_acc,
     methods: [uamp, mvcm], paper: [0.164, 0.901], where: "§4.4 overall; Table 3",
     text: "Across all scenarios UAMP has superior ride comfort to MVCM (cautious traffic)"}
  - {id: all-5avs-jacc-mvcm, kind: ordering, study: penetration, condition: 5 AVs, metric: J_acc,
     methods: [uamp, mvcm], paper: qualitative, where: "§4.4 overall; figure without data",
     text: "Across all scenarios UAMP has superior ride comfort to MVCM (5 AVs)"}
  - {id: all-20avs-jacc-mvcm, kind: ordering, study: penetration, condition: 20 AVs, metric: J_acc,
     methods: [uamp, mvcm], paper: qualitative, where: "§4.4 overall; figure without data",
     text: "Across all scenarios UAMP has superior ride comfort to MVCM (20 AVs)"}
  - {id: all-low-success-rmappo, kind: ordering, study: density, condition: Low, metric: R_success,
     methods: [uamp, rmappo], paper: qualitative, where: "§4.4 overall; no table",
     text: "Across all scenarios UAMP is safer than rMAPPO (low density)"}
  - {id: all-low-success-mvcm, kind: ordering, study: density, condition: Low, metric: R_success,
     methods: [uamp, mvcm], paper: qualitative, where: "§4.4 overall; no table",
     text: "Across all scenarios UAMP is safer than MVCM (low density)"}
  - {id: all-medium-success-rmappo, kind: ordering, study: density, condition: Medium, metric: R_success,
     methods: [uamp, rmappo], paper: qualitative, where: "§4.4 overall; no table",
     text: "Across all scenarios UAMP is safer than rMAPPO (medium density, balanced mix, 10 AVs)"}
  - {id: all-medium-success-mvcm, kind: ordering, study: density, condition: Medium, metric: R_success,
     methods: [uamp, mvcm], paper: qualitative, where: "§4.4 overall; no table",
     text: "Across all scenarios UAMP is safer than MVCM (medium density, balanced mix, 10 AVs)"}
  - {id: all-high-success-rmappo, kind: ordering, study: density, condition: High, metric: R_success,
     methods: [uamp, rmappo], paper: qualitative, where: "§4.4 overall; no table",
     text: "Across all scenarios UAMP is safer than rMAPPO (high density)"}
  - {id: all-high-success-mvcm, kind: ordering, study: density, condition: High, metric: R_success,
     methods: [uamp, mvcm], paper: qualitative, where: "§4.4 overall; no table",
     text: "Across all scenarios UAMP is safer than MVCM (high density)"}
  - {id: all-5avs-success-rmappo, kind: ordering, study: penetration, condition: 5 AVs, metric: R_success,
     methods: [uamp, rmappo], paper: qualitative, where: "§4.4 overall; no table",
     text: "Across all scenarios UAMP is safer than rMAPPO (5 AVs)"}
  - {id: all-5avs-success-mvcm, kind: ordering, study: penetration, condition: 5 AVs, metric: R_success,
     methods: [uamp, mvcm], paper: qualitative, where: "§4.4 overall; no table",
     text: "Across all scenarios UAMP is safer than MVCM (5 AVs)"}
  - {id: all-20avs-success-rmappo, kind: ordering, study: penetration, condition: 20 AVs, metric: R_success,
     methods: [uamp, rmappo], paper: qualitative, where: "§4.4 overall; no table",
     text: "Across all scenarios UAMP is safer than rMAPPO (20 AVs)"}
  - {id: all-20avs-success-mvcm, kind: ordering, study: penetration, condition: 20 AVs, metric: R_success,
     methods: [uamp, mvcm], paper: qualitative, where: "§4.4 overall; no table",
     text: "Across all scenarios UAMP is safer than MVCM (20 AVs)"}
  - {id: all-cautious-success-rmappo, kind: ordering, study: styles, condition: Cautious, metric: R_success,
     methods: [uamp, rmappo], paper: qualitative, where: "§4.4 overall; no table",
     text: "Across all scenarios UAMP is safer than rMAPPO (cautious traffic)"}
  - {id: all-cautious-success-mvcm, kind: ordering, study: styles, condition: Cautious, metric: R_success,
     methods: [uamp, mvcm], paper: qualitative, where: "§4.4 overall; no table",
     text: "Across all scenarios UAMP is safer than MVCM (cautious traffic)"}
  - {id: all-aggressive-success-rmappo, kind: ordering, study: styles, condition: Aggressive, metric: R_success,
     methods: [uamp, rmappo], paper: qualitative, where: "§4.4 overall; no table",
     text: "Across all scenarios UAMP is safer than rMAPPO (aggressive traffic)"}
  - {id: all-aggressive-success-mvcm, kind: ordering, study: styles, condition: Aggressive, metric: R_success,
     methods: [uamp, mvcm], paper: qualitative, where: "§4.4 overall; no table",
     text: "Across all scenarios UAMP is safer than MVCM (aggressive traffic)"}

inconsistencies:
  # -- every percentage of the text against the table it cites: (A - B) / B ---------------------
  - {id: pct-rl-2lane-ttravel-rmappo, claim: rl-2lane-ttravel-rmappo, where: "§4.2 RL-based; T1 2-Lane T_travel",
     what: "34.8% shorter travel time than rMAPPO in 2-Lane",
     arithmetic: "UAMP 38.400, rMAPPO 58.900: (38.400 - 58.900) / 58.900 = -20.500 / 58.900 = -34.80%",
     finding: "matches", verdict: consistent}
  - {id: pct-rl-3lane-ttravel-rmappo, claim: rl-3lane-ttravel-rmappo, where: "§4.2 RL-based; T1 3-Lane T_travel",
     what: "36.0% shorter travel time than rMAPPO in 3-Lane",
     arithmetic: "UAMP 31.600, rMAPPO 49.400: (31.600 - 49.400) / 49.400 = -17.800 / 49.400 = -36.03%",
     finding: "matches", verdict: consistent}
  - {id: pct-rl-2lane-jacc-ippo, claim: rl-2lane-jacc-ippo, where: "§4.2 RL-based; T1 2-Lane J_acc",
     what: "41.2% lower acceleration cost than IPPO in 2-Lane",
     arithmetic: "UAMP 0.143, IPPO 0.243: (0.143 - 0.243) / 0.243 = -0.100 / 0.243 = -41.15%",
     finding: "matches (41.15% rounds to 41.2%)", verdict: consistent}
  - {id: pct-rl-4lane-jacc-ippo, claim: rl-4lane-jacc-ippo, where: "§4.2 RL-based; T1 4-Lane J_acc",
     what: "34.7% lower acceleration cost than IPPO in 4-Lane",
     arithmetic: "UAMP 0.567, IPPO 0.869: (0.567 - 0.869) / 0.869 = -0.302 / 0.869 = -34.75%",
     finding: "34.75% rounds to 34.8%, the text prints 34.7% (cut, not rounded)", verdict: rounding}
  - {id: pct-pred-2lane-success-pdrl, claim: pred-2lane-success-pdrl, where: "§4.2 prediction-based; T1 2-Lane R_success",
     what: "6.4% higher success rate than P-DRL in 2-Lane",
     arithmetic: "UAMP 1.000, P-DRL 0.940: (1.000 - 0.940) / 0.940 = 0.060 / 0.940 = +6.38%",
     finding: "matches as a relative change (the difference is 6.0 percentage points)", verdict: consistent}
  - {id: pct-pred-2lane-success-mappo-pis, claim: pred-2lane-success-mappo-pis,
     where: "§4.2 prediction-based; T1 2-Lane R_success", what: "9.9% higher success rate than MAPPO-PIS in 2-Lane",
     arithmetic: "UAMP 1.000, MAPPO-PIS 0.910: (1.000 - 0.910) / 0.910 = 0.090 / 0.910 = +9.89%",
     finding: "matches as a relative change (the difference is 9.0 percentage points)", verdict: consistent}
  - {id: pct-pred-3lane-success-pdrl, claim: pred-3lane-success-pdrl, where: "§4.2 prediction-based; T1 3-Lane R_success",
     what: "2.0% higher success rate than P-DRL in 3-Lane",
     arithmetic: "UAMP 1.000, P-DRL 0.980: (1.000 - 0.980) / 0.980 = 0.020 / 0.980 = +2.04%",
     finding: "matches", verdict: consistent}
  - {id: pct-pred-4lane-success-pdrl, claim: pred-4lane-success-pdrl, where: "§4.2 prediction-based; T1 4-Lane R_success",
     what: "2.0% higher success rate than P-DRL in 4-Lane",
     arithmetic: "UAMP 1.000, P-DRL 0.980: (1.000 - 0.980) / 0.980 = 0.020 / 0.980 = +2.04%",
     finding: "matches", verdict: consistent}
  - {id: pct-pred-2lane-jacc-pdrl, claim: pred-2lane-jacc-pdrl, where: "§4.2 prediction-based; T1 2-Lane J_acc",
     what: "72.3% lower acceleration cost than P-DRL in 2-Lane",
     arithmetic: "UAMP 0.143, P-DRL 0.516: (0.143 - 0.516) / 0.516 = -0.373 / 0.516 = -72.29%",
     finding: "matches", verdict: consistent}
  - {id: pct-pred-4lane-jacc-pdrl, claim: pred-4lane-jacc-pdrl, where: "§4.2 prediction-based; T1 4-Lane J_acc",
     what: "31.9% lower acceleration cost than P-DRL in 4-Lane",
     arithmetic: "UAMP 0.567, P-DRL 0.832: (0.567 - 0.832) / 0.832 = -0.265 / 0.832 = -31.85%",
     finding: "matches", verdict: consistent}
  - {id: pct-dens-high-ttravel-rmappo, claim: dens-high-ttravel-rmappo, where: "§4.4 density; T2 High T_travel",
     what: "about 10.9% shorter travel time than rMAPPO at high density",
     arithmetic: "UAMP 19.500, rMAPPO 21.880: (19.500 - 21.880) / 21.880 = -2.380 / 21.880 = -10.88%",
     finding: "matches", verdict: consistent}
  - {id: pct-dens-high-jacc-rmappo, claim: dens-high-jacc-rmappo, where: "§4.4 density; T2 High J_acc",
     what: "about 23.6% lower acceleration cost than rMAPPO at high density",
     arithmetic: "UAMP 0.399, rMAPPO 0.522: (0.399 - 0.522) / 0.522 = -0.123 / 0.522 = -23.56%",
     finding: "matches", verdict: consistent}

  # -- the tables against each other ------------------------------------------------------------
  - {id: medium-ttravel-vs-table1, where: "T2 Medium, T3 Medium, T1 3-Lane",
     what: "The Medium rows of Tables 2 and 3 are one setting (3 lanes, 1200 veh/h, balanced mix, 10 AVs), that of
       Table 1's 3-Lane column, and should print its T_travel",
     arithmetic: "T2 Medium = T3 Medium: MVCM 14.827, rMAPPO 14.70, UAMP 14.000; T1 3-Lane: MVCM 34.700, rMAPPO
       49.400, UAMP 31.600; T1 / T2: 34.700 / 14.827 = 2.34, 49.400 / 14.70 = 3.36, 31.600 / 14.000 = 2.26",
     finding: "the two Medium rows agree with each other and disagree with Table 1 by a factor of 2.3-3.4; at
       Table 1's 3-Lane V_avg of MVCM, 14.739 m/s x 14.827 steps = 218.5 m, against 14.739 x 34.700 = 511.4 m",
     verdict: inconsistent}
  - {id: medium-jacc-vs-table1, where: "T2 Medium, T3 Medium, T1 3-Lane",
     what: "The same Medium rows against Table 1's 3-Lane J_acc",
     arithmetic: "T2 Medium = T3 Medium: MVCM 0.885, rMAPPO 0.787, UAMP 0.454; T1 3-Lane: MVCM 0.368, rMAPPO 0.658,
       UAMP 0.203; T1 / T2: 0.368 / 0.885 = 0.42, 0.658 / 0.787 = 0.84, 0.203 / 0.454 = 0.45",
     finding: "Table 1's acceleration costs are 0.42-0.84 of the Medium rows'", verdict: inconsistent}
  - {id: medium-order-vs-table1, where: "T2 Medium, T3 Medium, T1 3-Lane",
     what: "The order of MVCM and rMAPPO in the one setting",
     arithmetic: "T1 3-Lane: MVCM 34.700 < rMAPPO 49.400 (T_travel), MVCM 0.368 < rMAPPO 0.658 (J_acc); Medium:
       rMAPPO 14.70 < MVCM 14.827 (T_travel), rMAPPO 0.787 < MVCM 0.885 (J_acc)",
     finding: "MVCM beats rMAPPO on both metrics in Table 1 and loses to it on both in Tables 2 and 3",
     verdict: inconsistent}

  # -- the text against Table 1 -------------------------------------------------------------------
  - {id: all-methods-success-2lane, where: "§4.2 RL-based; T1 2-Lane R_success",
     what: "\"In the 2-Lane scenario, where all methods achieve a success rate of 1.0\"",
     arithmetic: "T1 2-Lane R_success: MVCM 1.000, rMAPPO 0.850, IPPO 1.000, P-DRL 0.940, MAPPO-PIS 0.910, UAMP 1.000",
     finding: "three of the six methods are below 1.0; the next paragraph's 6.4% and 9.9% success gains of UAMP in
       2-Lane say so too", verdict: inconsistent}
  - {id: same-success-3lane-rmappo, where: "§4.2 RL-based; T1 3-Lane R_success",
     what: "\"in the 3-Lane configuration, UAMP shortens travel time by 36.0% relative to rMAPPO while maintaining the
       same success rate\"",
     arithmetic: "T1 3-Lane R_success: UAMP 1.000, rMAPPO 0.910: (1.000 - 0.910) / 0.910 = +9.89%",
     finding: "the success rates are not the same: UAMP's is 9.9% higher", verdict: inconsistent}
  - {id: success-higher-mappo-pis-4lane, claim: pred-4lane-success-mappo-pis, where: "§4.2 prediction-based; T1 4-Lane R_success",
     what: "\"UAMP consistently achieves higher success rates than both P-DRL and MAPPO-PIS\"",
     arithmetic: "T1 R_success, UAMP against P-DRL and MAPPO-PIS: 2-Lane 1.000 > 0.940, 0.910; 3-Lane 1.000 > 0.980,
       0.960; 4-Lane 1.000 > 0.980, 1.000 = 1.000",
     finding: "in 4-Lane UAMP ties MAPPO-PIS at 1.000", verdict: inconsistent}
  - {id: mvcm-slower-4lane, claim: rule-4lane-vavg-mvcm, where: "§4.2 rule-based; T1 V_avg",
     what: "\"MVCM exhibits lower average speed ... compared to UAMP\"",
     arithmetic: "T1 V_avg, UAMP against MVCM: 2-Lane 15.242 > 13.236, 3-Lane 17.472 > 14.739, 4-Lane 20.286 < 20.529:
       (20.286 - 20.529) / 20.529 = -1.18%",
     finding: "in 4-Lane MVCM is faster than UAMP", verdict: inconsistent}
  - {id: mvcm-safety, where: "§4.2 rule-based; T1 R_success",
     what: "\"UAMP adapts its decisions ..., enabling smoother interactions and improved safety\" (against MVCM)",
     arithmetic: "T1 R_success, MVCM and UAMP: 1.000 and 1.000 in 2-, 3- and 4-Lane",
     finding: "no safety gain over MVCM is shown: both succeed on every trip", verdict: inconsistent}
  - {id: vavg-comparable-4lane, claim: rl-vavg-comparable-4lane-ippo, where: "§4.2 RL-based and prediction-based; T1 4-Lane V_avg",
     what: "\"UAMP maintains comparable or higher average speed across all configurations\"",
     arithmetic: "T1 4-Lane V_avg: UAMP 20.286; IPPO 22.579: (20.286 - 22.579) / 22.579 = -10.16%; rMAPPO 21.443:
       -5.40%; MAPPO-PIS 20.623: -1.63%; MVCM 20.529: -1.18%; P-DRL 18.955: +7.02%",
     finding: "in 4-Lane UAMP is the second slowest of six, 10.2% below IPPO; 'comparable' is a stretch",
     verdict: doubtful}
  - {id: mappo-pis-jacc-all, where: "§4.2 prediction-based; T1 J_acc",
     what: "\"consistently achieving lower jerk than MAPPO-PIS across all configurations\"",
     arithmetic: "T1 J_acc, UAMP against MAPPO-PIS: 2-Lane 0.143 < 0.422, 3-Lane 0.203 < 0.209, 4-Lane 0.567 < 0.632",
     finding: "holds; in 3-Lane by 0.006 (2.9%)", verdict: consistent}
  - {id: jerk-is-not-jacc, where: "§4.2; §4.1 eq. (19)",
     what: "The text calls the J_acc reductions (41.2%, 34.7%, 72.3%, 31.9%) reductions of \"acceleration jerk\"",
     arithmetic: "eq. (19): J_acc = mean over AVs of sqrt(mean_t a_t^2), the RMS of the longitudinal acceleration",
     finding: "J_acc measures acceleration, not jerk (its time derivative)", verdict: inconsistent}
  - {id: variance-is-not-jacc, where: "§4.4 penetration; §4.1 eq. (19)",
     what: "\"UAMP consistently maintains lower acceleration variance\" (the penetration figure's J_acc)",
     arithmetic: "eq. (19): J_acc = mean over AVs of sqrt(mean_t a_t^2), no mean subtracted",
     finding: "J_acc is the root mean square of the acceleration, not its variance (nor its square)",
     verdict: inconsistent}
  - {id: table1-speed-vs-time, where: "T1 V_avg, T_travel",
     what: "Average speed and travel time within Table 1: on one road, a faster AV should take fewer steps",
     arithmetic: "T1 V_avg x T_travel, 2-Lane: MVCM 13.236 x 38.400 = 508.3, UAMP 15.242 x 38.400 = 585.3, rMAPPO
       470.8, IPPO 598.0, P-DRL 634.3, MAPPO-PIS 740.0; 3-Lane: MVCM 511.4, UAMP 552.1, rMAPPO 747.7; 4-Lane: UAMP
       20.286 x 21.300 = 432.1, MAPPO-PIS 573.3",
     finding: "in 2-Lane MVCM and UAMP take the same 38.400 steps at speeds 15% apart; in 4-Lane UAMP has the
       shortest trips while four methods are faster; in 3-Lane rMAPPO is faster than MVCM, IPPO and P-DRL yet
       takes the second-longest trips. V_avg averages over the episode and T_travel over completed trips (§4.1), so
       the products need not match, but they span 432-748 over the same roads",
     verdict: doubtful}
  - {id: bold-ties-table1, where: "T1",
     what: "Table 1 prints UAMP's figures in bold as the best of their column",
     arithmetic: "2-Lane T_travel: MVCM 38.400 = UAMP 38.400; R_success 1.000 also for MVCM (every layout), IPPO
       (2-, 4-Lane), rMAPPO and MAPPO-PIS (4-Lane)",
     finding: "ties are bold for UAMP alone", verdict: inconsistent}

  # -- the text against Tables 2 and 3, and the figures ----------------------------------------------
  - {id: density-outperforms, where: "§4.4 density; T2",
     what: "\"UAMP consistently outperforms rMAPPO and MVCM across low, medium, and high density scenarios\"",
     arithmetic: "T2 T_travel UAMP / rMAPPO / MVCM: Low 15.500 < 15.80, 18.220; Medium 14.000 < 14.70, 14.827; High
       19.500 < 21.88, 22.300; J_acc: Low 0.099 < 0.982, 0.668; Medium 0.454 < 0.787, 0.885; High 0.399 < 0.522, 0.897",
     finding: "holds on both printed metrics at every density", verdict: consistent}
  - {id: density-low-slower, where: "§4.4 density; T2 T_travel",
     what: "Travel time against density",
     arithmetic: "T2 T_travel Low against Medium: MVCM 18.220 > 14.827, rMAPPO 15.80 > 14.70, UAMP 15.500 > 14.000",
     finding: "every method takes longer at 800 veh/h than at 1200 veh/h; the text does not say why sparser
       traffic is slower", verdict: doubtful}
  - {id: density-stable-jacc, where: "§4.4 density; T2 J_acc, T_travel",
     what: "\"explicitly modeling intent uncertainty enables UAMP to remain stable as interaction complexity increases\"",
     arithmetic: "T2 J_acc Low, Medium, High: UAMP 0.099, 0.454, 0.399; rMAPPO 0.982, 0.787, 0.522; UAMP against
       rMAPPO: -89.92%, -42.31%, -23.56%; T_travel: -1.90%, -4.76%, -10.88%",
     finding: "UAMP's acceleration cost grows 4.6-fold from low to medium density while rMAPPO's falls, so its comfort
       advantage shrinks from 90% to 24% as density rises; only its travel-time advantage grows",
     verdict: doubtful}
  - {id: styles-aggressive-ttravel, where: "§4.4 styles; T3 Aggressive",
     what: "\"In aggressive traffic, although UAMP exhibits a longer travel time, it achieves a substantially lower
       acceleration cost\"",
     arithmetic: "T3 Aggressive T_travel: UAMP 20.900, rMAPPO 18.200: (20.900 - 18.200) / 18.200 = +14.84%; MVCM
       19.500: +7.18%; J_acc: UAMP 0.174 < rMAPPO 0.762, MVCM 1.042",
     finding: "the text states UAMP's longer trips itself; they contradict only the abstract's and conclusion's
       'maintaining traffic efficiency', and the 'consistent' improvements of §4.2", verdict: consistent}
  - {id: styles-robustness, where: "§4.4 styles and overall; T3",
     what: "UAMP's robustness as human driving turns from cautious to aggressive",
     arithmetic: "T3 T_travel Cautious to Aggressive: UAMP 11.400 to 20.900 (+83.33%), rMAPPO 12.90 to 18.200
       (+41.09%), MVCM 14.611 to 19.500 (+33.46%); UAMP J_acc Cautious, Medium, Aggressive: 0.164, 0.454, 0.174;
       rMAPPO 0.819, 0.787, 0.762",
     finding: "UAMP's trips lengthen twice as much as rMAPPO's, from the table's best to its worst, and its comfort in
       aggressive traffic is 2.6 times better than in the balanced mix; rMAPPO's acceleration cost falls as traffic
       turns aggressive, against the premise that uncertainty rises",
     verdict: doubtful}
  - {id: overall-safety, where: "§4.4 overall; T2, T3, penetration figure",
     what: "\"Overall, across all scenarios, UAMP exhibits superior robustness in terms of safety and ride comfort\"",
     arithmetic: "T2 and T3 print T_travel and J_acc only; the penetration figure has no image",
     finding: "no success rate or collision count backs 'safety' in §4.4", verdict: unsupported}
  - {id: empty-figures, where: "§4.3 ablation figure, §4.4 penetration figure",
     what: "The ablation and penetration claims cite figures",
     arithmetic: "both figures are \\includegraphics{ } with no file",
     finding: "the paper gives no number for either study; its claims there are qualitative only",
     verdict: unsupported}
