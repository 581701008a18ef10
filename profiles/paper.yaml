# The paper's sizes (AssemLM, DESIGN 5): for GPU machines. Merged over params.yaml:
#   dvc exp run $(assemlm params --profile paper --dvc-args)
# or the Prefect deployment 'assemlm-pipeline/paper'.
assets:
  procedural:
    instances_per_category: 2000
bench:
  points: 1024
  test_fraction: 0.1
  num_shards: 256
  manual_size: 576
  workers: 16
model:
  backbone: Qwen/Qwen3-VL-2B-Instruct
  encoder_width: 1024
  knn: 20
  tokens_per_cloud: 256
warmup:
  epochs: 100
  batch_size: 32
sft:
  epochs: 12
  batch_size: 4
  bf16: true
  gradient_checkpointing: true
