# Generated from src/assemlm/stages.py by `assemlm dvc-yaml`; do not edit by hand.
stages:
  ingest:
    desc: Build the asset store (canonical frame) from the configured sources.
    cmd: assemlm ingest
    params:
    - seed
    - assets
    deps:
    - data/raw
    - src/assemlm/assets
    - src/assemlm/geometry
    - src/assemlm/seeding.py
    - src/assemlm/registry.py
    outs:
    - data/assets
    metrics:
    - metrics/ingest.json:
        cache: false
        persist: true
  generate:
    desc: 'AssemBench steps: order, clouds, labels, manuals, instructions -> Parquet shards.'
    cmd: assemlm generate
    params:
    - seed
    - assets.contact_tau
    - bench.points
    - bench.surface_samples
    - bench.perturbation
    - bench.local
    - bench.test_fraction
    - bench.num_shards
    - bench.manual_size
    - bench.instructions
    - pose
    deps:
    - data/assets
    - src/assemlm/bench
    - src/assemlm/geometry
    - src/assemlm/assets/store.py
    - src/assemlm/seeding.py
    outs:
    - data/bench:
        persist: true
    metrics:
    - metrics/generate.json:
        cache: false
        persist: true
  warmup:
    desc: 'Geometry warm-up: point encoder + pose head on the train clouds (resumes after a kill).'
    cmd: assemlm warmup
    params:
    - seed
    - model.encoder
    - model.encoder_width
    - model.encoder_channels
    - model.knn
    - model.encoder_batch_statistics
    - warmup
    deps:
    - data/bench
    - src/assemlm/training
    - src/assemlm/model
    - src/assemlm/geometry
    - src/assemlm/bench/shards.py
    - src/assemlm/bench/loaders.py
    - src/assemlm/steps.py
    - src/assemlm/seeding.py
    outs:
    - models/warmup:
        persist: true
    metrics:
    - metrics/warmup.json:
        cache: false
        persist: true
  warmup_dgcnn:
    desc: The same warm-up with the plain DGCNN encoder (the w/o-equivariance ablation).
    cmd: assemlm warmup_dgcnn
    params:
    - seed
    - model.encoder_width
    - model.encoder_channels
    - model.knn
    - model.encoder_batch_statistics
    - warmup
    deps:
    - data/bench
    - src/assemlm/training
    - src/assemlm/model
    - src/assemlm/geometry
    - src/assemlm/bench/shards.py
    - src/assemlm/bench/loaders.py
    - src/assemlm/steps.py
    - src/assemlm/seeding.py
    outs:
    - models/warmup_dgcnn:
        persist: true
    metrics:
    - metrics/warmup_dgcnn.json:
        cache: false
        persist: true
  sft:
    desc: SFT of AssemLM on the pose tokens (resumes after a kill); registers the MLflow candidate.
    cmd: assemlm sft
    params:
    - seed
    - model
    - sft
    - pose
    - bench.manual_size
    deps:
    - models/warmup
    - models/warmup_dgcnn
    - data/bench
    - src/assemlm/training
    - src/assemlm/model
    - src/assemlm/geometry
    - src/assemlm/bench/shards.py
    - src/assemlm/bench/loaders.py
    - src/assemlm/steps.py
    - src/assemlm/seeding.py
    outs:
    - models/sft:
        persist: true
    metrics:
    - metrics/sft.json:
        cache: false
        persist: true
  sft_ablations:
    desc: The SFT ablation models listed in sft.ablations (none in the tiny profile).
    cmd: assemlm sft_ablations
    params:
    - seed
    - model
    - sft
    - pose
    - bench.manual_size
    deps:
    - models/warmup
    - models/warmup_dgcnn
    - data/bench
    - src/assemlm/training
    - src/assemlm/model
    - src/assemlm/geometry
    - src/assemlm/bench/shards.py
    - src/assemlm/bench/loaders.py
    - src/assemlm/steps.py
    - src/assemlm/seeding.py
    outs:
    - models/sft_ablations:
        persist: true
    metrics:
    - metrics/sft_ablations.json:
        cache: false
        persist: true
  evaluate:
    desc: Metric tables (DESIGN 6) of every method in eval.methods on the test split.
    cmd: assemlm evaluate
    params:
    - seed
    - pose
    - eval
    - model.decoding
    - model.expected_value_decoding
    - sft.manual_style
    - sft.instruction
    - sft.registered_model
    deps:
    - data/bench
    - models/warmup
    - models/warmup_dgcnn
    - models/sft
    - models/sft_ablations
    - src/assemlm/eval
    - src/assemlm/model
    - src/assemlm/steps.py
    - src/assemlm/geometry
    - src/assemlm/bench/shards.py
    outs:
    - reports/eval
    metrics:
    - metrics/eval.json:
        cache: false
        persist: true
    plots:
    - reports/plots:
        cache: false
  release:
    desc: The trained models as released models, each with its model card (README.md) and release.json.
    cmd: assemlm release
    params:
    - profile
    - seed
    - assets
    - bench
    - pose
    - model
    - warmup
    - sft
    - eval.methods
    deps:
    - data/bench
    - models/warmup
    - models/sft
    - reports/eval
    - metrics/warmup.json
    - metrics/sft.json
    - src/assemlm/release.py
    - src/assemlm/bench/shards.py
    outs:
    - models/release
    metrics:
    - metrics/release.json:
        cache: false
        persist: true
  verify:
    desc: 'Physical verification (DESIGN 12): every evaluated pose checked in pybullet; physics SR beside
      geometric SR.'
    cmd: assemlm verify
    params:
    - sim.density_kg_m3
    - sim.friction
    - sim.time_step_s
    - sim.solver_iterations
    - sim.collision_margin_m
    - sim.contact_slop_m
    - sim.decomposition
    - sim.splits
    - sim.methods
    - sim.unitless_scale_m
    - sim.static_shapes
    - sim.exact_static_faces
    - sim.penetration_share
    - sim.penetration_floor_m
    - sim.contact_share
    - sim.contact_floor_m
    - sim.settle_time_s
    - sim.drift_share
    - sim.drift_floor_m
    - sim.max_tilt_deg
    - sim.joined_macro_categories
    - sim.approach_share
    - sim.insertion_time_s
    - sim.hold_time_s
    - sim.insertion_force_n
    - sim.insertion_force_weights
    - sim.reach_share
    - sim.reach_floor_m
    - sim.reach_deg
    - sim.screw_isolation
    - sim.screw_max_turns
    - sim.screw_step_deg
    - sim.pictures
    - sim.workers
    deps:
    - reports/eval
    - data/bench
    - data/assets
    - src/assemlm/sim
    - src/assemlm/geometry
    - src/assemlm/bench/shards.py
    - src/assemlm/assets/store.py
    outs:
    - reports/verify:
        persist: true
    - data/sim:
        persist: true
    metrics:
    - metrics/verify.json:
        cache: false
        persist: true
    plots:
    - reports/verify_plots:
        cache: false
  finetune:
    desc: The trained models fine-tuned on each real task's own generated data (sim.finetune), for the
      twin's -ft methods.
    cmd: assemlm finetune
    params:
    - seed
    - assets.contact_tau
    - bench
    - model
    - pose
    - warmup
    - sft
    - sim.tasks
    - sim.finetune
    deps:
    - models/warmup
    - models/sft
    - src/assemlm/twin/finetune.py
    - src/assemlm/assets
    - src/assemlm/bench
    - src/assemlm/training
    - src/assemlm/model
    - src/assemlm/geometry
    outs:
    - data/finetune:
        persist: true
    - models/finetune:
        persist: true
    metrics:
    - metrics/finetune.json:
        cache: false
        persist: true
  twin:
    desc: 'The four real tasks on a simulated Rizon 4s (DESIGN 9): k/30 per task and method beside the
      paper''s figures.'
    cmd: assemlm twin
    params:
    - sim.density_kg_m3
    - sim.friction
    - sim.time_step_s
    - sim.solver_iterations
    - sim.collision_margin_m
    - sim.contact_slop_m
    - sim.decomposition
    - sim.trials
    - sim.tasks
    - sim.twin
    - seed
    - bench.points
    - bench.surface_samples
    - bench.manual_size
    - bench.instructions
    - assets.contact_tau
    - sft.manual_style
    - sft.instruction
    deps:
    - models/warmup
    - models/sft
    - models/finetune
    - src/assemlm/twin
    - src/assemlm/sim
    - src/assemlm/geometry
    - src/assemlm/assets/procedural
    - src/assemlm/bench
    - src/assemlm/model
    - src/assemlm/predict
    outs:
    - reports/sim:
        persist: true
    - data/twin:
        persist: true
    - real_logs/sim:
        persist: true
    metrics:
    - metrics/twin.json:
        cache: false
        persist: true
  replay:
    desc: 'Robot recordings (real_logs: MCAP, rosbag2, ROS 1) replayed offline into the twin''s success
      tables, FK checks and re-inference (DESIGN 8).'
    cmd: assemlm replay
    params:
    - logs
    deps:
    - real_logs
    - models/sft
    - src/assemlm/replay
    - src/assemlm/logs
    - src/assemlm/twin
    outs:
    - reports/replay
    metrics:
    - metrics/replay.json:
        cache: false
        persist: true
plots:
- reports/plots/rmse_t:
    x: rmse_t
    y: category
    template: bar_horizontal
    title: RMSE(T) per category
- reports/plots/scd:
    x: scd
    y: category
    template: bar_horizontal
    title: SCD per category
- reports/verify_plots/sr:
    x: sr
    y: category
    template: bar_horizontal
    title: Geometric SR per category (verify)
- reports/verify_plots/physics_sr:
    x: physics_sr
    y: category
    template: bar_horizontal
    title: Physics SR per category (verify)
