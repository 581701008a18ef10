# The paper's sizes (AssemLM, DESIGN 5): for GPU machines. Merged over params.yaml:
#   dvc exp run $(assemlm params --profile paper --dvc-args)
# or the Prefect deployment 'assemlm-pipeline/paper'.
profile: paper
assets:
  procedural:
    instances_per_category: 800   # x 39 categories: about 31K objects
  workers: 16
  sources:
    - adapter: furniture_bench
      path: .cache/furniture_bench
    - adapter: ikea_manual        # the zero-shot set: put data/parts/ of IKEA-Manuals-at-Work here
      path: data/raw/ikea_manual
      required: false
    - adapter: partnet
      path: data/raw/partnet
      required: false
    - adapter: breaking_bad
      path: data/raw/breaking_bad
      required: false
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
  lr: 2.0e-05
  ablations: [no_manual, no_instruction, no_deepstack, dgcnn, no_warmup]
  bf16: true
  gradient_checkpointing: true
eval:
  # The paper's table: baselines, AssemLM and its ablations. Left out: symmetry-floor and
  # mirror-symmetry-floor (about 0.24 s and 0.53 s per step at 1024 points on one CPU core:
  # 1 and 2.2 hours for the paper's 15K test steps), slot-ambiguity and nearest-neighbours
  # (diagnostics for the small profiles; add them back with -S where wanted).
  methods: [identity, oracle-quantized, geometry-only, geometry-only-dgcnn, assemlm, assemlm-expected, assemlm-free,
            assemlm-no-manual, assemlm-no-instruction, assemlm-no-deepstack, assemlm-dgcnn, assemlm-no-warmup]
sim:
  trials: 30                      # the paper's 30 seeds per real task on the twin
  finetune:                       # the paper: 330 epochs at batch 4 on each task's data
    instances: 100
    warmup_epochs: 330
    sft_epochs: 330
    batch_size: 4
