# The `medium` profile: the small profile's settings with 4x the objects (40 instances per
# procedural category) and the `points` read-out with its global axes, cross-attention,
# vector offsets, the Euclidean translation loss and the contact loss (the best geometry-only
# settings measured; README), for data-scaling checks of the geometry-only model (about
# 42 min of warm-up on 2 CPU cores), with every real furniture model in training and the
# IKEA-Manual pieces as the zero-shot split.
# Merged over params.yaml:
#   dvc exp run $(assemlm params --profile medium --dvc-args)
profile: medium
assets:
  procedural:
    instances_per_category: 40    # x 39 categories
  sources:                        # every real furniture model in training (test by hash)
    - adapter: furniture_bench
      path: .cache/furniture_bench
    - adapter: ikea_furniture_env
      path: ../shared/data/ikea_furniture_env
      required: false
    - adapter: ikea_manual        # zero-shot; point it at the full data/parts/ folder for the paper's set
      path: ../shared/data/ikea_manual_sample
      required: false
bench:
  test_fraction: 0.15
warmup:
  head: points
  global_axes: true
  cross_attention: 4
  vector_offsets: true
  translation_loss: euclidean
  contact_loss_weight: 1.0
  grad_clip: null   # the rotation branch's large gradient would set every step's scale
  epochs: 12
  warmup_steps: 200
  val_every: 500
  checkpoint_every: 500
  log_every: 20
sft:
  val_every: 200
  checkpoint_every: 200
  log_every: 20
sim:
  trials: 30                      # the paper's 30 seeds per real task on the twin
  finetune:
    instances: 16
    warmup_epochs: 40
    sft_epochs: 5
