# The budget profiles every study runs at (`uamp grid run STUDY --profile NAME`).
# A study file may change a profile's training budget for itself (`steps: {paper: 300000}`)
# or define profiles of its own (`profiles:`, the same fields as here).
#
#   steps                   training budget of a learned cell [agent decisions]
#   seeds                   training seeds of a learned method (a rule-based one has one cell, seed 0)
#   eval_episodes           held-out evaluation episodes of every cell
#   episodes_per_iteration  episodes collected per PPO iteration
#   overrides               scenario / env settings of every cell, under each condition's own
#   ppo                     PPOConfig settings of every learned cell, under a row variant's own
#   until_flat              train each learned cell until its held-out curve has flattened, steps being
#                           the cap (docs/design.md, "Budgets that converge"; default false)
#
# Numbers are written as they are meant (300.0 for a length): a cell's key hashes its settings.

# Minutes on 2 cores: a 300 m road, 3 AVs, tiny budgets. Checks the machinery, not the methods.
smoke:
  steps: 1500
  seeds: [0]
  eval_episodes: 2
  episodes_per_iteration: 2
  overrides: {length_m: 300.0, num_avs: 3, warmup_s: 20.0, max_episode_s: 100.0, av_window_s: 60.0}

# The README's first command: the full road, one seed, about a minute of training per method
# (at 40k steps both rMAPPO and UAMP were still "keep the lane at the limit", identical).
demo:
  steps: 100000
  seeds: [0]
  eval_episodes: 10
  episodes_per_iteration: 8

# The paper's setting: full road, 10 AVs, 3 training seeds, 20 held-out episodes, at the learning
# recipe's budget of 300k agent steps (docs/results/learning-recipe/). The held-out traffic is the
# benchmarks' (`uamp bench learn`, study ucvl-check: 2**31 + 1e6), so that their cells are the
# studies' own and train once. The free-flow twins pin wave 1's 150k steps and 2**31 + 2e6.
paper:
  steps: 300000
  seeds: [0, 1, 2]
  eval_episodes: 20
  episodes_per_iteration: 8
  eval_seed: 2148483648
