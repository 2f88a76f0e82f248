# The paper's ablation: UAMP without intent prediction and without the UCVL target, on the
# main table's three highways (its UAMP cells are the main table's).
name: ablation
title: "Ablation: UAMP and its two variants"
conditions:
  - {label: 2-Lane, preset: 2lane}
  - {label: 3-Lane, preset: 3lane}
  - {label: 4-Lane, preset: 4lane}
methods: [uamp, uamp-no-intent, uamp-no-ucvl]
