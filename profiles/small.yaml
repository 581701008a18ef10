# The `small` profile: more objects and a longer warm-up than `tiny`, sized so that training
# (warmup + warmup_dgcnn) takes about an hour on 2 CPU cores. Merged over params.yaml:
#   dvc exp run $(assemlm params --profile small --dvc-args)
profile: small
assets:
  procedural:
    instances_per_category: 10    # x 39 categories
bench:
  test_fraction: 0.15
warmup:
  head: kabsch                    # the equivariant read-out (the rotated-test comparison needs it)
  epochs: 60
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
    instances: 8
    warmup_epochs: 20
    sft_epochs: 3
