# AssemLM settings: the single source of every setting, validated by src/assemlm/config.py.
# These values are the `tiny` profile (the whole pipeline on 2 CPU cores in minutes).
# Other profiles override parts of this file: profiles/paper.yaml (the paper's sizes).
profile: tiny               # which profile these settings are (profiles/*.yaml set their own name)
seed: 0

assets:                     # `assemlm ingest`
  procedural:               # the procedural library (categories: [] for none)
    categories: [
      # daily objects (incl. the four real-task sets)
      bottle_cap, build_blocks, coin_slot_box, cup_saucer, flower_vase, insert_flower,
      insert_plug, kettle_lid, key_lock, nut_bolt, peg_in_hole, plate_rack, plug_socket,
      postbox_letter, pot_lid, shape_sorter, store_cans, toaster_bread, usb_plug_port,
      # furniture
      bench, chair, desk, four_leg_table, shelf, storage_cabinet, table,
      # fragments
      broken_box, fragment_bowl, fragment_cookie, fragment_mirror, fragment_mug,
      fragment_plate, fragment_ring, fragment_spoon, fragment_statue, fragment_teacup,
      fragment_teapot, fragment_vase, fragment_wine_glass]
    instances_per_category: 2
  sources:                  # file-based sources: {adapter, path, source, options, required, split}
    - adapter: furniture_bench    # the real FurnitureBench parts (wheel fetched from PyPI, sha256-checked)
      path: .cache/furniture_bench
    - adapter: ikea_furniture_env # real IKEA furniture models (MuJoCo), train/test by hash
      path: ../shared/data/ikea_furniture_env
      options: {categories: [bench, chair, desk, table]}
      required: false             # skipped (and reported) where ../shared is absent
    - adapter: ikea_manual        # the zero-shot source: IKEA-Manuals-at-Work pieces (split: zeroshot)
      path: ../shared/data/ikea_manual_sample
      required: false
  contact_tau: 0.06         # contact distance, canonical units (DESIGN 3.3)
  workers: 2                # processes ingesting objects in parallel

bench:                      # `assemlm generate`
  points: 256               # N per cloud after FPS (paper: 1024)
  surface_samples: 10240    # area-weighted samples per part before FPS
  perturbation: so3         # so3 (benchmark) | local (real tasks)
  local:
    max_rot_deg: 10.0
    max_trans: 0.1
  test_fraction: 0.2        # share of objects (by stable id hash) in the test split
  num_shards: 8             # per split; a multiple of 8
  manual_size: 64           # manual image side in px (paper: 576)
  workers: 2                # processes of the local pool for the per-shard fan-out
  dask_address: null        # null: process pool | local: local Dask cluster | tcp://host:8786
  instructions:
    candidates: 8           # candidates drawn per step and kind (rejection sampling)
    threshold: 0.5          # judge scores below this are rejected
    llm:                    # optional OpenAI-compatible chat endpoint (off: url null)
      url: null
      model: null
      api_key_env: OPENAI_API_KEY
      candidates: 2
      timeout_s: 30.0

pose:
  translation_range: 1.0    # translation / range before the 201-bin tokenizer

model:                      # AssemLM; encoder settings also used by the warm-up stages
  backbone: tiny            # tiny | a local Qwen3-VL directory | a hub id
  encoder: vn_dgcnn         # vn_dgcnn | dgcnn (w/o equivariance ablation)
  encoder_width: 64         # f (paper: 1024)
  encoder_channels: 21      # graph layers' VN channels (paper: 64 // 3 = 21)
  knn: 10                   # k neighbours (paper: 20)
  encoder_batch_statistics: false # batch norms in training: true, batch statistics (public VN-DGCNN) | false, fixed ones
  tokens_per_cloud: 8       # point tokens per cloud (paper: 256)
  decoding: constrained     # constrained | free
  expected_value_decoding: false
  use_manual: true
  use_instruction: true
  use_deepstack: true
  use_warmup: true

warmup:                     # `assemlm warmup` (and warmup_dgcnn): encoder + pose head
  head: mlp                 # mlp (the paper's) | kabsch (equivariant SVD read-out) | frames | points
  hidden: 256               # MLP head width
  vectors: 16               # matched vectors of the kabsch head, anchors of the points head
  point_descriptors: 8      # VN combinations per point of the points head
  global_axes: false        # points head: also each point's coordinates along its cloud's mean VN axes
  cross_attention: 0        # points head: attention heads by which fixed points read the moving cloud
  vector_offsets: false     # points head: anchors also move along the VN vectors where they sit
  relative_position: false  # head sees the clouds' centroid offset (for the local policy)
  init_from: null           # a warm-up model dir whose weights start the run (longer training)
  epochs: 2
  batch_size: 8             # per process
  lr: 0.001                 # AdamW peak, cosine decay
  weight_decay: 0.0
  warmup_steps: 0
  grad_clip: 1.0
  translation_loss: l1      # l1 (the paper's) | euclidean (frame-independent distance)
  translation_loss_weight: 1.0
  rotation_loss_weight: 1.0
  rotation_loss: geodesic   # geodesic (the paper's) | symmetric (the nearest rotation the part's symmetries allow)
  contact_loss_weight: 0.0  # points head: per-point contact loss (dense supervision); 0: off
  contact_radius: 0.05      # length scale of the contact targets exp(-d / radius)
  augment: so3              # so3 | yaw | none: random rotation of the input clouds per sample
  val_fraction: 0.1         # train objects held out for validation
  val_every: 100            # optimizer steps
  checkpoint_every: 100
  keep_checkpoints: 2
  log_every: 10
  num_workers: 0

sft:                        # `assemlm sft`: the whole model, cross-entropy on the 9 pose tokens
  epochs: 3
  batch_size: 2             # per device (paper: 4)
  grad_accum: 1             # batches per optimizer step
  lr: 0.001                 # AdamW peak, cosine decay (tiny: random backbone; paper profile: 2e-5)
  weight_decay: 0.0
  warmup_steps: 10
  grad_clip: 1.0
  manual_style: freestyle   # freestyle | non_freestyle | lineart (the paper's standard variant)
  instruction: vague        # vague | precise
  bf16: false               # bf16 mixed precision where the device supports it
  gradient_checkpointing: false
  val_fraction: 0.1         # train objects held out for validation
  val_samples: 32           # validation steps decoded
  val_every: 100            # optimizer steps
  checkpoint_every: 100
  keep_checkpoints: 2
  log_every: 10
  num_workers: 0
  ablations: []             # sft_ablations trains these: no_manual, no_instruction, no_deepstack, dgcnn, no_warmup
  registered_model: assemlm # MLflow model registry name (aliases: candidate, champion)

eval:                       # `assemlm evaluate`
  methods: [identity, oracle-quantized, symmetry-floor, mirror-symmetry-floor, slot-ambiguity, nearest-neighbours, geometry-only, geometry-only-dgcnn, assemlm, assemlm-expected, assemlm-free]
  success_threshold: 0.02   # SR counts SCD below this
  rotated_test: true        # also `test_so3`: test inputs rotated uniformly (equivariance check)

sim:                        # `assemlm verify` (DESIGN 12) and the real-task twin
  trials: 3                 # twin seeds 0..trials-1 per task and method (small, medium, paper: 30)
  tasks: [insert_plug, store_cans, insert_flower, build_blocks]
  splits: [test, zeroshot]  # evaluated splits whose predictions are checked (test_so3 too if listed)
  methods: null             # null: every evaluated method (the label and identity are always added)
  unitless_scale_m: 1.0     # object size (m) for sources without a unit (IKEA-Manual)
  density_kg_m3: 700.0      # moving part's mass from its hulls' volume
  friction: 0.8
  time_step_s: 0.004166666666666667  # 1/240 s
  solver_iterations: 50
  collision_margin_m: 0.0001
  contact_slop_m: 0.0005    # overlap the solver leaves unresolved (zero-clearance parts slide past each other)
  static_shapes: convex     # convex: assembled parts above exact_static_faces triangles as convex pieces | mesh
  exact_static_faces: 5000  # assembled parts up to this many triangles keep their exact surface
  # tolerances: a share of the object's size (scale_m) with a floor in metres
  penetration_share: 0.01   # largest overlap with the ground or an assembled part
  penetration_floor_m: 0.001
  contact_share: 0.01       # largest gap to the assembled parts (the part must touch them)
  contact_floor_m: 0.001
  settle_time_s: 0.15       # released with gravity along minus the approach direction
  drift_share: 0.02         # centre of mass drift while settling
  drift_floor_m: 0.002
  max_tilt_deg: 5.0
  joined_macro_categories: [furniture, fragment]   # their joints hold them (fasteners, glue): settling measured, not required
  approach_share: 0.1       # approach offset of the insertion test
  insertion_time_s: 0.15    # dragged from the offset to the pose (frictionless), then held
  hold_time_s: 0.05
  insertion_force_n: 20.0   # force limit: the larger of this and insertion_force_weights part weights
  insertion_force_weights: 3.0
  reach_share: 0.01         # the insertion must end this close (and within reach_deg)
  reach_floor_m: 0.001
  reach_deg: 3.0
  screw_isolation: 0.3      # a threaded joint is screwed: its contact's one sliding motion (singular value below this share of the next)
  screw_max_turns: 10.0     # at most this many turns over the approach offset
  screw_step_deg: 4.0       # the screwed insertion turns at most this per time step
  decomposition:            # moving parts: their hull if convex, else convex pieces (cached in data/sim)
    method: auto            # auto: exact prisms for axis-layered solids, else coacd up to coacd_max_faces triangles, vhacd above | coacd | vhacd
    threshold: 0.05         # CoACD concavity threshold
    max_hulls: 32
    coacd_max_faces: 4000   # CoACD takes minutes on real CAD parts of 10^4 triangles
    convex_ratio: 0.999     # volume / hull volume above which the part is its hull
  twin:                     # the real-task twin's trials (DESIGN 9)
    max_trans: 0.1          # the held part's seeded shift from its assembled pose (canonical units) ...
    max_rot_deg: 10.0       # ... and rotation about its centroid (the paper's perturbation)
    lift_m: 0.03            # held this far above every standing part
    approach_m: 0.02        # the descent along z starts this far above them
    speed: 0.5              # free moves: share of the joint velocity limits
    descent_speed_m_s: 0.02
    grasp_force_n: 30.0     # the grasp's hold while descending: a part pressed harder slips in the hand
    settle_s: 0.5           # simulated after release and retreat, before the criterion
    methods: [identity, oracle, geometry-only, assemlm, geometry-only-ft, assemlm-ft]   # -ft: sim.finetune's
    clouds: depth           # model inputs: depth (simulated depth cameras) | mesh (sampled from the meshes)
    depth_cameras: 3        # evenly around the object, 35 degrees up
    depth_px: 256           # each depth image's side (pixels)
    depth_noise_m: 0.0005   # range noise, standard deviation
  finetune:                 # `assemlm finetune`: copies of the models trained on each task's own data
    methods: [geometry-only, assemlm]   # the twin's geometry-only-ft and assemlm-ft ([] for none)
    instances: 4            # objects of the task's set generated (the paper's object first)
    warmup_epochs: 5        # from models/warmup (paper profile: 330 epochs at batch 4, as the paper)
    sft_epochs: 1           # from models/sft
    batch_size: 4
  pictures: 4               # steps pictured per split (settled scenes, reports/verify)
  workers: 2                # processes checking steps in parallel

logs:                       # `assemlm replay`: robot recordings into success tables (DESIGN 8)
  dir: real_logs            # every recording below (real_logs/sim: the twin's)
  fk_tolerance_m: 0.005     # a joint-7 generation fits when FK of the logged q is this close to the logged pose
  reinfer_model: models/sft/model   # re-inferred on the logged inputs against the logged pose (null: none)
  plots: true               # a figure per episode: TCP path, wrench, gripper width

tracking:
  experiment: assemlm
  uri: null                 # null: sqlite under .mlflow/ (MLFLOW_TRACKING_URI wins)

orchestration:              # Prefect flow (flows/pipeline.py)
  retries: 1
  retry_delay_s: 5.0
