# The README's first command: UAMP and rMAPPO trained briefly, beside MVCM.
name: demo
title: "Demonstration: MVCM, rMAPPO and UAMP on 3-Lane"
conditions:
  - {label: 3-Lane, preset: 3lane}
methods: [mvcm, rmappo, uamp]
