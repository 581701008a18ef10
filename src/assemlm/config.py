"""Settings: pydantic models for ``params.yaml``, the single source of every setting.

``params.yaml`` holds the ``tiny`` profile (the whole pipeline on 2 CPU cores in minutes).
Other profiles (``profiles/<name>.yaml``) are partial override files with the same
structure; they are merged over ``params.yaml`` and validated by the same models.

Every model forbids unknown keys, so a typo stops the run with the key's dotted path. Names
that plug-in registries define (procedural categories, source adapters, evaluated methods,
pose heads) are checked by the stages that use them, and all at once by
:func:`assemlm.stages.load_stage_params`: this module imports no plug-in.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

PROJECT_ROOT = Path(__file__).resolve().parents[2]
PARAMS_FILE = "params.yaml"
PROFILES_DIR = "profiles"


class ParamsError(ValueError):
    """A params file, profile or override that does not validate; the message names the key."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# ----------------------------------------------------------------------------- assets
class ProceduralConfig(_Section):
    categories: list[str] = Field(
        default=["peg_in_hole", "four_leg_table", "broken_box"],
        description="Registered procedural generators to run (see `assemlm.assets.procedural`); [] for none.",
    )
    instances_per_category: int = Field(default=10, ge=1, le=1_000_000)


class SourceConfig(_Section):
    """One file-based source: an adapter over a folder (or file) of inputs."""

    adapter: str = Field(description="A registered adapter (see `assemlm.assets.adapters`).")
    path: str = Field(min_length=1, description="Input folder or file, relative to the workspace.")
    source: str | None = Field(default=None, description="Store source name (default: the adapter's).")
    options: dict[str, Any] = Field(default={}, description="Adapter options (validated by the adapter).")
    required: bool = Field(default=True, description="False: a missing path is skipped (and reported).")
    split: Literal["zeroshot", "train", "test", "hash"] | None = Field(
        default=None,
        description="The split every object of the source joins (hash: by object hash); "
        "null: what the adapter or each object.yaml declares, else by hash.",
    )

    @property
    def source_name(self) -> str:
        return self.source or self.adapter


class AssetsConfig(_Section):
    procedural: ProceduralConfig = ProceduralConfig()
    sources: list[SourceConfig] = Field(default=[], description="File-based sources, ingested in order.")
    contact_tau: float = Field(default=0.06, gt=0, le=1, description="Contact distance (canonical units), DESIGN 3.3.")
    workers: int = Field(default=2, ge=1, le=512, description="Processes ingesting objects in parallel.")

    @model_validator(mode="after")
    def _some_source_once(self) -> AssetsConfig:
        names = [s.source_name for s in self.sources]
        if not names and not self.procedural.categories:
            raise ValueError("no sources: list procedural.categories and/or sources")
        if "procedural" in names or len(set(names)) != len(names):
            raise ValueError(f"source names must be unique and not 'procedural', got {names}")
        return self


# ----------------------------------------------------------------------------- bench
class LocalPerturbationConfig(_Section):
    max_rot_deg: float = Field(default=10.0, ge=0, le=180)
    max_trans: float = Field(default=0.1, ge=0, le=1)


class LLMConfig(_Section):
    """An optional OpenAI-compatible chat endpoint that adds instruction candidates and
    judges them; ``url: null`` (the default) keeps generation fully offline."""

    url: str | None = Field(default=None, description="Base URL, e.g. http://127.0.0.1:8000/v1.")
    model: str | None = None
    api_key_env: str = Field(default="OPENAI_API_KEY", description="Env var with the key.")
    candidates: int = Field(default=2, ge=1, le=32, description="Extra candidates per kind.")
    timeout_s: float = Field(default=30.0, gt=0, le=600)

    @model_validator(mode="after")
    def _model_with_url(self) -> LLMConfig:
        if self.url is not None and not self.model:
            raise ValueError("llm.url is set but llm.model is not")
        if self.url is not None and not self.url.startswith(("http://", "https://")):
            raise ValueError(f"llm.url must start with http:// or https://, got {self.url!r}")
        return self


class InstructionsConfig(_Section):
    candidates: int = Field(default=8, ge=1, le=256, description="Candidates drawn per kind.")
    threshold: float = Field(default=0.5, gt=0, le=1, description="Judge scores below are rejected.")
    llm: LLMConfig = LLMConfig()


class BenchConfig(_Section):
    points: int = Field(default=256, ge=16, le=65_536, description="N points per cloud after FPS.")
    surface_samples: int = Field(default=10_240, ge=16, le=1_000_000)
    perturbation: Literal["so3", "local"] = "so3"
    local: LocalPerturbationConfig = LocalPerturbationConfig()
    test_fraction: float = Field(default=0.1, gt=0, lt=1)
    num_shards: int = Field(default=8, ge=8, le=65_536, description="A multiple of 8.")
    manual_size: int = Field(default=64, ge=32, le=2048, description="Manual image side (px).")
    workers: int = Field(default=2, ge=1, le=512, description="Process-pool size (one machine).")
    dask_address: str | None = Field(
        default=None,
        description="null: a local process pool of `workers`; 'local': a local Dask cluster of "
        "`workers` processes; tcp://host:8786: an existing Dask scheduler (prefect-dask).",
    )
    instructions: InstructionsConfig = InstructionsConfig()

    @field_validator("dask_address")
    @classmethod
    def _dask_address(cls, address: str | None) -> str | None:
        if address is not None and address != "local" and "://" not in address:
            raise ValueError(f"expected null, 'local' or a scheduler URL like tcp://host:8786, got {address!r}")
        return address

    @field_validator("num_shards")
    @classmethod
    def _multiple_of_8(cls, n: int) -> int:
        if n % 8:
            raise ValueError(f"must be a multiple of 8, got {n}")
        return n

    @model_validator(mode="after")
    def _enough_samples(self) -> BenchConfig:
        if self.surface_samples < self.points:
            raise ValueError(f"surface_samples ({self.surface_samples}) must be >= points ({self.points})")
        return self


# ----------------------------------------------------------------------------- pose
class PoseConfig(_Section):
    translation_range: float = Field(
        default=1.0, gt=0, le=100, description="Translation is divided by this before binning."
    )


# ----------------------------------------------------------------------------- model / training
class ModelConfig(_Section):
    backbone: str = Field(default="tiny", description="'tiny' (random small Qwen3-VL) or a local dir / hub id.")
    encoder: Literal["vn_dgcnn", "dgcnn"] = "vn_dgcnn"
    encoder_width: int = Field(default=64, ge=8, le=4096, description="f (paper: 1024).")
    encoder_channels: int = Field(
        default=21, ge=1, le=1024,
        description="Graph layers' width: VN channels of vn_dgcnn, scalar channels of dgcnn (paper: 64 // 3 = 21).",
    )  # fmt: skip
    knn: int = Field(default=10, ge=2, le=128, description="k neighbours (paper: 20).")
    encoder_batch_statistics: bool = Field(
        default=True,
        description="The encoder's batch norms use batch statistics in training (the public VN-DGCNN); "
        "false: fixed ones, so a cloud's features do not depend on its batch.",
    )
    tokens_per_cloud: int = Field(default=8, ge=1, le=4096, description="Paper: 256.")
    decoding: Literal["constrained", "free"] = "constrained"
    expected_value_decoding: bool = False
    use_manual: bool = True
    use_instruction: bool = True
    use_deepstack: bool = True
    use_warmup: bool = True


class TrainingLoopConfig(_Section):
    """The settings of the one training loop (:mod:`assemlm.training.trainer`) that the warm-up
    and SFT sections share; each adds its own epochs, batch size and learning rate."""

    weight_decay: float = Field(default=0.0, ge=0, le=1)
    warmup_steps: int = Field(default=0, ge=0, description="Linear learning-rate ramp (optimizer steps).")
    grad_clip: float | None = Field(default=1.0, gt=0, description="Max gradient norm (null: off).")
    val_fraction: float = Field(
        default=0.1, ge=0, lt=1, description="Share of train objects (stable id hash) held out for validation."
    )
    val_every: int = Field(default=100, ge=1, description="Validate every this many optimizer steps (and at the end).")
    checkpoint_every: int = Field(default=100, ge=1, description="Checkpoint every this many optimizer steps.")
    keep_checkpoints: int = Field(default=2, ge=1, le=1000, description="Newest checkpoints kept.")
    log_every: int = Field(default=10, ge=1, description="Log the training loss every this many steps.")
    num_workers: int = Field(default=0, ge=0, le=64, description="DataLoader worker processes.")


class PoseHeadSettings(_Section):
    """The warm-up model's pose head (:mod:`assemlm.model.heads`), declared once: ``params.warmup``
    has these fields, and so has the saved model's config
    (:class:`assemlm.model.warmup.WarmupPoseConfig`), which takes them from the params as they are.
    The head's name is checked against the registry where the model is built."""

    head: str = Field(
        default="mlp",
        description="A registered pose head (assemlm.model.heads): mlp (the paper's) | kabsch (equivariant SVD "
        "read-out) | frames (equivariant, two-vector frames) | points (equivariant read-out of per-point features).",
    )
    hidden: int = Field(default=256, ge=8, le=16_384, description="MLP head hidden width.")
    vectors: int = Field(
        default=16, ge=3, le=1024, description="K matched vectors (kabsch head) or anchors (points head)."
    )
    point_descriptors: int = Field(
        default=8, ge=1, le=64, description="d VN combinations per point (points head): d^2 + d + 1 invariants."
    )
    global_axes: bool = Field(
        default=False,
        description="Points head: also each point's projections on its cloud's mean VN combinations "
        "(global axes the encoder learns) and their Gram matrix (d + d^2 invariants), so a point's "
        "descriptor says where it lies in the whole part, not only around it.",
    )
    cross_attention: int = Field(
        default=0,
        ge=0,
        le=64,
        description="Points head: attention heads by which each fixed point reads the moving cloud's "
        "point descriptors (0: off; the moving part then enters only through pooled descriptors).",
    )
    vector_offsets: bool = Field(
        default=False,
        description="Points head: each anchor may also move along the encoder's vectors at the "
        "fixed points it weights (e.g. a surface normal), so a part can sit off the fixed part's "
        "surface by an amount the moving part's shape sets.",
    )
    relative_position: bool = Field(
        default=False,
        description="The head also sees the input clouds' centroid offset and corrects it (for the "
        "`local` policy, where both clouds share a frame; not exactly equivariant).",
    )


class WarmupConfig(PoseHeadSettings, TrainingLoopConfig):
    """The geometry warm-up stage (DESIGN 5, stage 1): encoder + pose head, pose loss."""

    init_from: str | None = Field(
        default=None,
        description="A warm-up model directory (`models/warmup/model` of an earlier run, relative to "
        "the workspace) whose weights start the `warmup` stage instead of a random init: longer "
        "training or fine-tuning. Its model settings must equal this run's; `warmup_dgcnn` always "
        "starts from random weights.",
    )
    epochs: int = Field(default=2, ge=1, le=10_000)
    batch_size: int = Field(default=8, ge=1, le=4096, description="Per process.")
    lr: float = Field(default=1e-3, gt=0, le=1, description="Peak AdamW learning rate (cosine decay).")
    translation_loss: Literal["l1", "euclidean"] = Field(
        default="l1",
        description="l1 (per-axis mean absolute error, the paper's) | euclidean (the distance: "
        "frame-independent, the loss whose minimizer is RMSE(T)'s).",
    )
    translation_loss_weight: float = Field(default=1.0, ge=0)
    rotation_loss_weight: float = Field(default=1.0, ge=0)
    rotation_loss: Literal["geodesic", "symmetric"] = Field(
        default="geodesic",
        description="geodesic (against the label's rotation, the paper's) | symmetric (both loss "
        "terms against the member of the label's class, the moving part's self-symmetries, "
        "nearest to the prediction: a symmetric part has many correct rotations).",
    )
    contact_loss_weight: float = Field(
        default=0.0,
        ge=0,
        description="Points head: weight of a per-point contact loss (each point of both clouds "
        "predicts its closeness exp(-d / contact_radius) to the other part in the assembled pose; "
        "binary cross-entropy), dense supervision beside the pose loss; the fixed points' contact "
        "logits also feed the translation read-out. 0: off (the paper's warm-up).",
    )
    contact_radius: float = Field(
        default=0.05,
        gt=0,
        le=1,
        description="Length scale of the contact targets (canonical units; about the point spacing).",
    )
    augment: Literal["so3", "yaw", "none"] = Field(
        default="so3",
        description="Per-sample rotation of the input clouds (label updated exactly): so3: each "
        "cloud its own uniform rotation; yaw: one rotation about z for both (keeps up; `local`).",
    )

    @model_validator(mode="after")
    def _contact_needs_points_head(self) -> WarmupConfig:
        if self.contact_loss_weight > 0 and self.head != "points":
            raise ValueError(f"contact_loss_weight > 0 needs head: points (head is {self.head!r})")
        return self


#: SFT ablations (the paper's): each trains its own model under models/sft_<name>/.
SFT_ABLATIONS = ("no_manual", "no_instruction", "no_deepstack", "dgcnn", "no_warmup")


class SFTConfig(TrainingLoopConfig):
    """Stage 2 (DESIGN 5): the whole model, cross-entropy on the 9 pose tokens only."""

    epochs: int = Field(default=1, ge=1, le=10_000)
    batch_size: int = Field(default=2, ge=1, le=4096, description="Per device (paper: 4).")
    grad_accum: int = Field(default=1, ge=1, le=1024, description="Batches per optimizer step.")
    lr: float = Field(default=2e-5, gt=0, le=1, description="Peak AdamW learning rate (cosine decay).")
    manual_style: Literal["freestyle", "non_freestyle", "lineart"] = "freestyle"
    instruction: Literal["vague", "precise"] = "vague"
    bf16: bool = Field(default=False, description="bf16 mixed precision (where the device supports it).")
    gradient_checkpointing: bool = False
    val_samples: int = Field(default=64, ge=1, description="Validation steps decoded (the first ones, fixed).")
    ablations: list[Literal[SFT_ABLATIONS]] = Field(  # type: ignore[valid-type]
        default=[], description=f"Ablation models the sft_ablations stage trains (of {list(SFT_ABLATIONS)})."
    )
    registered_model: str = Field(default="assemlm", min_length=1, description="MLflow registry name.")


# ----------------------------------------------------------------------------- eval / sim / logs
class EvalConfig(_Section):
    methods: list[str] = Field(
        default=[
            "identity",
            "oracle-quantized",
            "symmetry-floor",
            "mirror-symmetry-floor",
            "slot-ambiguity",
            "nearest-neighbours",
            "geometry-only",
            "geometry-only-dgcnn",
            "assemlm",
            "assemlm-expected",
            "assemlm-free",
        ],
        min_length=1,
    )
    success_threshold: float = Field(default=0.02, gt=0, description="SR counts SCD below this.")
    rotated_test: bool = Field(
        default=True,
        description="Also evaluate split `test_so3`: the test steps with both input clouds rotated "
        "uniformly and independently (labels carried exactly), for the equivariance comparison.",
    )


class DecompositionConfig(_Section):
    """Convex decomposition of moving parts (:mod:`assemlm.sim.convex`)."""

    method: Literal["auto", "coacd", "vhacd"] = Field(
        default="auto",
        description="CoACD, V-HACD (vhacdx), or auto: axis-layered solids cut exactly into prisms, "
        "else CoACD up to coacd_max_faces triangles, V-HACD above.",
    )
    threshold: float = Field(default=0.05, gt=0, le=1, description="CoACD concavity threshold.")
    max_hulls: int = Field(default=32, ge=1, le=256)
    coacd_max_faces: int = Field(
        default=4000,
        ge=0,
        le=10_000_000,
        description="auto: larger concave components go to V-HACD (CoACD takes minutes).",
    )
    convex_ratio: float = Field(
        default=0.999, gt=0, le=1, description="A part filling this share of its hull is its hull."
    )


class TwinConfig(_Section):
    """The real-task twin's trials (:mod:`assemlm.twin`, DESIGN 9): the seeded perturbation of
    the part in the gripper and how the arm moves it."""

    max_trans: float = Field(default=0.1, ge=0, le=1, description="Horizontal shift (canonical units).")
    max_rot_deg: float = Field(default=10.0, ge=0, le=180)
    lift_m: float = Field(
        default=0.03, ge=0, le=1, description="The held part's lowest point is this far above every standing part."
    )
    approach_m: float = Field(
        default=0.02,
        gt=0,
        le=1,
        description="The descent to the predicted pose starts this far above the standing parts.",
    )
    speed: float = Field(default=0.5, gt=0, le=1, description="Free moves: share of the joint velocity limits.")
    descent_speed_m_s: float = Field(default=0.02, gt=0, le=1)
    grasp_force_n: float = Field(
        default=30.0, gt=0, le=1e4, description="The grasp's hold: a part pressed harder slips in the hand."
    )
    settle_s: float = Field(default=0.5, ge=0, le=60, description="Simulated after release and retreat.")
    methods: list[str] = Field(
        default=["identity", "oracle", "geometry-only", "assemlm"],
        min_length=1,
        description="Twin methods run (identity, oracle, geometry-only, assemlm, geometry-only-ft, assemlm-ft).",
    )
    clouds: Literal["depth", "mesh"] = Field(
        default="depth", description="The model's input clouds: simulated depth cameras, or samples of the meshes."
    )
    depth_cameras: int = Field(default=3, ge=1, le=16, description="Depth cameras evenly around the object.")
    depth_px: int = Field(default=256, ge=16, le=2048, description="Each depth image's side (pixels).")
    depth_noise_m: float = Field(default=0.0005, ge=0, le=0.1, description="Range noise (standard deviation, m).")


class FinetuneConfig(_Section):
    """Fine-tuning on each real task's own generated data (:mod:`assemlm.twin.finetune`; the
    paper: 330 epochs at batch 4)."""

    methods: list[Literal["geometry-only", "assemlm"]] = Field(
        default=[], description="Models fine-tuned per task (twin methods <name>-ft); [] for none."
    )
    instances: int = Field(default=8, ge=1, le=100_000, description="Objects of the task's set (the paper's first).")
    warmup_epochs: int = Field(default=20, ge=1, le=10_000)
    sft_epochs: int = Field(default=3, ge=1, le=10_000)
    batch_size: int = Field(default=4, ge=1, le=4096)


class SimConfig(_Section):
    """Physical verification (DESIGN 12) and the real-task twin. Tolerances are a share of the
    object's size (scale_m) with a floor in metres."""

    trials: int = Field(default=30, ge=1, le=10_000, description="Seeds 0..trials-1.")
    tasks: list[Literal["insert_plug", "store_cans", "insert_flower", "build_blocks"]] = Field(
        default=["insert_plug", "store_cans", "insert_flower", "build_blocks"], min_length=1
    )
    splits: list[Literal["test", "test_so3", "zeroshot"]] = Field(
        default=["test", "zeroshot"], min_length=1, description="Evaluated splits whose predictions are verified."
    )
    methods: list[str] | None = Field(default=None, description="Methods verified; null: every evaluated one.")
    unitless_scale_m: float = Field(
        default=1.0, gt=0, le=100, description="Object size (m) used for sources without a unit (scale_m null)."
    )
    density_kg_m3: float = Field(default=700.0, gt=0, le=50_000)
    friction: float = Field(default=0.8, ge=0, le=10)
    time_step_s: float = Field(default=1 / 240, gt=0, le=0.05)
    solver_iterations: int = Field(default=50, ge=1, le=1000)
    collision_margin_m: float = Field(default=0.0001, ge=0, le=0.01)
    contact_slop_m: float = Field(
        default=0.0005,
        ge=0,
        le=0.01,
        description="Overlap the solver leaves unresolved (parts meeting at zero clearance).",
    )
    static_shapes: Literal["convex", "mesh"] = Field(
        default="convex",
        description="convex: assembled parts above exact_static_faces triangles as convex pieces; "
        "mesh: all as exact (concave) triangle meshes.",
    )
    exact_static_faces: int = Field(default=5000, ge=0, le=10_000_000)
    penetration_share: float = Field(default=0.01, ge=0, le=1)
    penetration_floor_m: float = Field(default=0.001, ge=0, le=1)
    contact_share: float = Field(default=0.01, ge=0, le=1)
    contact_floor_m: float = Field(default=0.001, ge=0, le=1)
    settle_time_s: float = Field(default=0.15, gt=0, le=60)
    drift_share: float = Field(default=0.02, ge=0, le=1)
    drift_floor_m: float = Field(default=0.002, ge=0, le=1)
    max_tilt_deg: float = Field(default=5.0, gt=0, le=180)
    joined_macro_categories: list[Literal["daily", "furniture", "fragment"]] = Field(
        default=["furniture", "fragment"],
        description="Macro categories whose parts their joints hold (fasteners, glue): settling is "
        "measured, not required.",
    )
    approach_share: float = Field(default=0.1, gt=0, le=10, description="Approach offset, share of the size.")
    insertion_time_s: float = Field(default=0.15, gt=0, le=60)
    hold_time_s: float = Field(default=0.05, ge=0, le=60)
    insertion_force_n: float = Field(default=20.0, gt=0, le=1e6)
    insertion_force_weights: float = Field(
        default=3.0, ge=0, le=1e3, description="The force limit is at least this many part weights."
    )
    reach_share: float = Field(default=0.01, ge=0, le=1)
    reach_floor_m: float = Field(default=0.001, ge=0, le=1)
    reach_deg: float = Field(default=3.0, gt=0, le=180)
    screw_isolation: float = Field(
        default=0.3,
        gt=0,
        le=1,
        description="A contact names a thread (its one sliding motion a screw) when its smallest "
        "singular value is below this share of the next.",
    )
    screw_max_turns: float = Field(
        default=10.0, gt=0, le=1000, description="Most turns screwed over the approach offset."
    )
    screw_step_deg: float = Field(default=4.0, gt=0, le=90, description="Most a screw insertion turns per time step.")
    decomposition: DecompositionConfig = DecompositionConfig()
    twin: TwinConfig = TwinConfig()
    finetune: FinetuneConfig = FinetuneConfig()
    pictures: int = Field(default=4, ge=0, le=100, description="Steps pictured per split (settled scenes).")
    workers: int = Field(default=2, ge=1, le=512, description="Processes verifying steps in parallel.")


#: The ``sim`` settings each stage reads (its DVC params; the twin's are also the fingerprint of
#: its finished trials): the physics both share, then each one's own.
_PHYSICS_SETTINGS = (
    "sim.density_kg_m3",
    "sim.friction",
    "sim.time_step_s",
    "sim.solver_iterations",
    "sim.collision_margin_m",
    "sim.contact_slop_m",
    "sim.decomposition",
)
VERIFY_SETTINGS = (
    *_PHYSICS_SETTINGS,
    "sim.splits",
    "sim.methods",
    "sim.unitless_scale_m",
    "sim.static_shapes",
    "sim.exact_static_faces",
    "sim.penetration_share",
    "sim.penetration_floor_m",
    "sim.contact_share",
    "sim.contact_floor_m",
    "sim.settle_time_s",
    "sim.drift_share",
    "sim.drift_floor_m",
    "sim.max_tilt_deg",
    "sim.joined_macro_categories",
    "sim.approach_share",
    "sim.insertion_time_s",
    "sim.hold_time_s",
    "sim.insertion_force_n",
    "sim.insertion_force_weights",
    "sim.reach_share",
    "sim.reach_floor_m",
    "sim.reach_deg",
    "sim.screw_isolation",
    "sim.screw_max_turns",
    "sim.screw_step_deg",
    "sim.pictures",
    "sim.workers",
)
#: The twin's model inputs: the clouds' size and the manuals and instructions (twin.prompts).
TWIN_SETTINGS = (
    *_PHYSICS_SETTINGS,
    "sim.trials",
    "sim.tasks",
    "sim.twin",
    "seed",
    "bench.points",
    "bench.surface_samples",
    "bench.manual_size",
    "bench.instructions",
    "assets.contact_tau",
    "sft.manual_style",
    "sft.instruction",
)

#: The settings AssemBench's bytes depend on (the generate stage's DVC params and its shards'
#: fingerprint). Not bench.workers / bench.dask_address: where it runs changes no byte.
GENERATE_SETTINGS = (
    "seed",
    "assets.contact_tau",
    "bench.points",
    "bench.surface_samples",
    "bench.perturbation",
    "bench.local",
    "bench.test_fraction",
    "bench.num_shards",
    "bench.manual_size",
    "bench.instructions",
    "pose",
)
#: A warm-up's settings but the encoder (``model.encoder``, which each warm-up stage sets):
#: its DVC params with the encoder's, and its resume fingerprint with the encoder's kind.
WARMUP_SETTINGS = (
    "seed",
    "model.encoder_width",
    "model.encoder_channels",
    "model.knn",
    "model.encoder_batch_statistics",
    "warmup",
)
#: What every SFT run reads (its DVC params and resume fingerprint). Not
#: eval.success_threshold: it only sets how validation counts SR, and must not retrain.
SFT_SETTINGS = ("seed", "model", "sft", "pose", "bench.manual_size")

#: What a released model depends on (recorded with it by the release stage).
RELEASE_SETTINGS = ("profile", "seed", "assets", "bench", "pose", "model", "warmup", "sft")


class LogsConfig(_Section):
    """Robot-log replay (DESIGN 8; :mod:`assemlm.replay`)."""

    dir: str = Field(default="real_logs", description="Recordings to replay (repo-relative).")
    fk_tolerance_m: float = Field(
        default=0.005, gt=0, le=1, description="A joint-7 generation fits when its FK is this close to the logged pose."
    )
    reinfer_model: str | None = Field(
        default="models/sft/model", description="Model re-inferred on the logged inputs (null: none)."
    )
    plots: bool = Field(default=True, description="A figure per episode (TCP path, wrench, gripper).")


class TrackingConfig(_Section):
    experiment: str = Field(default="assemlm", min_length=1)
    uri: str | None = Field(
        default=None,
        description="MLflow tracking URI; null = SQLite under .mlflow/ (MLFLOW_TRACKING_URI wins).",
    )


class OrchestrationConfig(_Section):
    retries: int = Field(default=1, ge=0, le=10, description="Prefect retries per stage task.")
    retry_delay_s: float = Field(default=5.0, ge=0, le=3600)


class Params(_Section):
    profile: str = Field(
        default="tiny",
        pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$",
        description="The profile these settings are (each profile file sets it): named on the model cards of "
        "the release stage.",
    )
    seed: int = Field(default=0, ge=0, lt=2**32)
    assets: AssetsConfig = AssetsConfig()
    bench: BenchConfig = BenchConfig()
    pose: PoseConfig = PoseConfig()
    model: ModelConfig = ModelConfig()
    warmup: WarmupConfig = WarmupConfig()
    sft: SFTConfig = SFTConfig()
    eval: EvalConfig = EvalConfig()
    sim: SimConfig = SimConfig()
    logs: LogsConfig = LogsConfig()
    tracking: TrackingConfig = TrackingConfig()
    orchestration: OrchestrationConfig = OrchestrationConfig()

    def section(self, dotted: str) -> Any:
        """The value at a dotted key, e.g. ``params.section("bench.points")``."""
        value: Any = self
        for part in dotted.split("."):
            value = getattr(value, part)
        return value


# ----------------------------------------------------------------------------- loading
def _jsonable(value: Any) -> Any:
    return value.model_dump(mode="json") if isinstance(value, BaseModel) else value


def format_validation_error(err: ValidationError, source: str) -> str:
    """One line per bad key: ``bench.points: Input should be ... (got -3)``."""
    lines = [f"{source}: invalid settings"]
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "<root>"
        if e["type"] == "extra_forbidden":
            lines.append(f"  {key}: unknown key")
            continue
        got = e.get("input")
        suffix = "" if isinstance(got, dict) else f" (got {got!r})"
        lines.append(f"  {key}: {e['msg']}{suffix}")
    return "\n".join(lines)


def settings_error(source: str, problems: list[str]) -> ParamsError:
    """The error for ``key: problem`` lines found after validation (names no registry knows),
    in the form of :func:`format_validation_error`."""
    return ParamsError("\n".join([f"{source}: invalid settings", *(f"  {p}" for p in problems)]))


def deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """A new dict: ``override`` merged into ``base``, recursing into nested dicts."""
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def unflatten(dotted: dict[str, Any]) -> dict[str, Any]:
    """``{"sft.lr": 1e-4}`` -> ``{"sft": {"lr": 1e-4}}``."""
    nested: dict[str, Any] = {}
    for key, value in dotted.items():
        node = nested
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ParamsError(f"override {key!r}: {p!r} is set to a value and to a section")
        node[leaf] = value
    return nested


def flatten(nested: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"sft": {"lr": 1e-4}}`` -> ``{"sft.lr": 1e-4}`` (lists stay values)."""
    flat: dict[str, Any] = {}
    for key, value in nested.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            flat.update(flatten(value, f"{dotted}."))
        else:
            flat[dotted] = value
    return flat


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in one mapping (the last would win)."""


def _unique_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                "while reading a mapping", node.start_mark, f"found the key {key!r} twice", key_node.start_mark
            )
        seen.add(key)
    return yaml.SafeLoader.construct_mapping(loader, node, deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def read_yaml(path: Path) -> dict[str, Any]:
    """A YAML mapping from ``path`` (a key given twice is an error); errors name the file."""
    try:
        data = yaml.load(path.read_text(), Loader=_UniqueKeyLoader) or {}
    except FileNotFoundError:
        raise ParamsError(f"{path}: file not found") from None
    except yaml.YAMLError as exc:
        raise ParamsError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ParamsError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def profile_dirs(root: Path = PROJECT_ROOT) -> list[Path]:
    """Where profiles are looked up: ``<root>/profiles`` (the workspace of the params file),
    then the project's own ``profiles/``, so a profile name works from any directory."""
    dirs = [Path(root).resolve() / PROFILES_DIR, PROJECT_ROOT / PROFILES_DIR]
    return list(dict.fromkeys(dirs))


def profile_path(name: str, root: Path = PROJECT_ROOT) -> Path | None:
    """The file of profile ``name``: a path to a YAML file as given, else the first
    ``<dir>/<name>.yaml`` of :func:`profile_dirs` (``None`` when there is none)."""
    given = Path(name)
    if given.suffix in (".yaml", ".yml") and given.is_file():
        return given
    return next((d / f"{name}.yaml" for d in profile_dirs(root) if (d / f"{name}.yaml").is_file()), None)


def available_profiles(root: Path = PROJECT_ROOT) -> list[str]:
    found = {p.stem for d in profile_dirs(root) for p in d.glob("*.yaml")}
    return ["tiny"] + sorted(found - {"tiny"})


def profile_overrides(name: str, root: Path = PROJECT_ROOT) -> dict[str, Any]:
    """The dotted overrides a profile makes (``tiny`` is params.yaml itself: none)."""
    if name == "tiny":
        return {}
    path = profile_path(name, root)
    if path is None:
        raise ParamsError(f"unknown profile {name!r}; allowed: {available_profiles(root)}")
    return flatten(read_yaml(path))


def validate(data: dict[str, Any], source: str = "params") -> Params:
    """Validate a settings mapping, raising :class:`ParamsError` that names every bad key."""
    try:
        return Params.model_validate(data)
    except ValidationError as err:
        raise ParamsError(format_validation_error(err, source)) from None


def missing_settings(data: dict[str, Any]) -> list[str]:
    """The dotted keys of every setting that the settings mapping ``data`` leaves out."""
    given = flatten(data)
    return sorted(k for k in flatten(Params().model_dump(mode="json")) if k not in given)


def load_params(
    path: str | Path = PARAMS_FILE,
    profile: str | None = None,
    overrides: dict[str, Any] | None = None,
) -> Params:
    """Load ``params.yaml``, then merge a profile and dotted overrides, and validate. The file
    must hold every setting (it is the defaults: the code's field defaults never fill a gap
    in it); profiles and overrides change parts of it."""
    path = Path(path)
    data = read_yaml(path)
    missing = missing_settings(data)
    if missing:
        sections = sorted({k.split(".")[0] for k in missing})
        raise ParamsError(
            f"{path}: {len(missing)} settings missing (sections {', '.join(sections)}: "
            f"{', '.join(missing[:8])}{', ...' if len(missing) > 8 else ''}); every setting must be in "
            f"the file: start from the project's params.yaml or `assemlm params > {path.name}`"
        )
    source = str(path)
    if profile:
        data = deep_merge(data, unflatten(profile_overrides(profile, path.resolve().parent)))
        source += f" + profile {profile}"
    if overrides:
        data = deep_merge(data, unflatten(overrides))
        source += " + overrides"
    return validate(data, source)


def params_hash(params: Params, keys: tuple[str, ...] | None = None) -> str:
    """A stable 16-hex-digit hash of every setting, or of the dotted ``keys`` only."""
    data = params.model_dump(mode="json")
    if keys is not None:
        data = {k: _jsonable(params.section(k)) for k in keys}
    blob = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def write_overrides(path: Path, overrides: dict[str, Any]) -> None:
    """Set dotted ``overrides`` in the YAML file at ``path`` in place, keeping its comments
    and layout (what ``dvc exp run -S`` does). Validate the merged settings first."""
    from ruamel.yaml import YAML

    rt = YAML()
    rt.preserve_quotes = True
    data = rt.load(path.read_text())
    for key, value in overrides.items():
        node = data
        *parents, leaf = key.split(".")
        for p in parents:
            if p not in node:
                node[p] = {}
            node = node[p]
        node[leaf] = value
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as f:
        rt.dump(data, f)
    tmp.replace(path)
