# The 2-lane budget question: the main table's methods and the ablation's variants on 2 lanes at
# 300k agent steps, the budget of 3 and 4 lanes. These cells trained first (23 December); most of
# their learning curves were still rising at the end (8 of the 15 learned seeds of the main table),
# so the main table and the ablation now train 600k on 2 lanes, and this study keeps the 300k cells
# as what the shorter budget gave (docs/design.md, "Compute"). Every cell is done in
# docs/results/paper-store (`uamp report budget-2lane --profile paper --store docs/results/paper-store`).
name: budget-2lane
title: "The 2-lane methods at 300k agent steps, half the budget the main table now trains there"
conditions:
  - {label: 2-Lane, preset: 2lane}
methods: [mvcm, keep, max-speed, safe-follow, rmappo, ippo, pdrl, mappo-pis, uamp, uamp-no-intent, uamp-no-ucvl]
curve:
  # the main table's held-out checks, so that its cells are the ones trained then
  paper: {every: 20, episodes: 20}
