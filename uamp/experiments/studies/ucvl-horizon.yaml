# Why is UAMP faster and less safe than its ablation w/o UCVL (docs/results/ucvl-check-check)? UCVL
# subtracts from V(o') a robustness gap that, over training, is a near-constant share g of |V|: on
# 3-Lane aggressive, seeds 0-2, g = 0.037-0.043 on the 92% of steps whose leader is 5 s or more
# away and 0.061-0.066 on the others (each cell's result.json, train.ucvl_gaps). Then
# y = r + gamma (V' - gap') ~ r + gamma (1 - g) V': the calibrated target acts as a shorter discount,
# 0.99 * (1 - 0.042) ~ 0.95, a horizon of about 20 decisions instead of 100, and a myopic policy
# values surviving to collect its later rewards less. GAE still sums UAMP's TD errors with
# gamma * lambda = 0.99 * 0.95 ~ 0.94, so the twin of UAMP w/o UCVL with the shorter bootstrap is
# gamma 0.95 with lambda 0.99 (0.95 * 0.99 ~ 0.94): its advantages and value targets have UAMP's
# form with g constant. If that is the mechanism, it drives as UAMP does. Seeds 0-2 of UAMP and UAMP
# w/o UCVL are ucvl-check's cells
# (`uamp grid run ucvl-horizon --profile check --reuse docs/results/ucvl-check-store`).
name: ucvl-horizon
title: "Is UCVL's gap a shorter horizon? UAMP vs UAMP w/o UCVL with its discount, or a shorter one, 3-Lane aggressive"
conditions:
  - {label: Aggressive, preset: 3lane, overrides: {style_mix: aggressive}}
methods: [uamp, uamp-no-ucvl, uamp-no-ucvl-short]
variants:
  uamp-no-ucvl-short: {method: uamp-no-ucvl, ppo: {gamma: 0.95, gae_lambda: 0.99},
                       name: "UAMP w/o UCVL, gamma 0.95, lambda 0.99"}
profiles:
  # ucvl-check's profile, so that its cells are this study's
  check: {steps: 300000, seeds: [0, 1, 2], eval_episodes: 20, episodes_per_iteration: 8,
          eval_seed: 2148483648}
curve:
  check: {every: 20, episodes: 20}
