# uamp tune rmappo on 3lane: trial 4 of 7 finished, value 8.647
# (mean held-out return per AV trip, standard reward). uamp.train(**this), or its ppo: in a study file
method: rmappo
scenario: 3lane
total_steps: 100000
ppo:
  lr: 0.0002341613356439926
  lr_anneal: true
  entropy_coef: 0.010658958395175954
  gamma: 0.9770303843441129
  gae_lambda: 0.8754329841117736
  clip_eps: 0.2537820322331433
  epochs: 8
  minibatches: 8
  hidden: [256, 256]
  obs_norm: false
episodes_per_iteration: 16
overrides: {reward.collision: 24.215483631509542, role_gap_features: true}
