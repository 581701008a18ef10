"""The ``finetune`` stage: the trained models fine-tuned on each real task's own generated data
(the paper fine-tunes AssemLM on each task, 330 epochs at batch 4; ``sim.finetune`` sets what
the profiles use), for the twin's methods ``geometry-only-ft`` and ``assemlm-ft``.

Per task of ``sim.tasks``: the task set's procedural generator makes ``sim.finetune.instances``
objects (the paper's object first, then jittered ones) that go through ``ingest`` and
``generate`` into ``data/finetune/<task>/`` (every other setting as the main data's; all
objects in training, no validation); the warm-up model starts from ``models/warmup/model`` and
AssemLM from ``models/sft/model``, each trained ``sim.finetune.warmup_epochs`` /
``sft_epochs`` epochs at batch ``sim.finetune.batch_size`` into
``models/finetune/<task>/{warmup,sft}/``. Only the models of ``sim.finetune.methods`` are
trained. Ingest, generate and both trainings resume after a kill, as their stages do.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from assemlm.config import Params

DATA_DIR = "data/finetune"
MODELS_DIR = "models/finetune"
#: The trained model each model-driven twin method runs (and its fine-tuned copies start from).
MODEL_DIRS = {"geometry-only": "models/warmup/model", "assemlm": "models/sft/model"}
#: The folder of each fine-tunable twin method's copies.
BASE = {"geometry-only": "warmup", "assemlm": "sft"}


def finetuned_dir(workdir: Path, task: str, method: str) -> Path:
    """Where ``method``'s (``geometry-only`` or ``assemlm``) copy fine-tuned on ``task`` is saved."""
    return workdir / MODELS_DIR / task / BASE[method]


def task_params(params: Params, task: str, steps: int | None = None) -> Params:
    """The settings of ``task``'s fine-tuning: its generator alone, every object in training,
    the fine-tuning's epochs and batch size (at most ``steps``, the task data's), no validation."""
    cfg = params.sim.finetune
    batch = cfg.batch_size if steps is None else max(1, min(cfg.batch_size, steps))
    data = params.model_dump()
    data["assets"].update(sources=[], procedural={"categories": [task], "instances_per_category": cfg.instances})
    data["bench"]["test_fraction"] = 1e-6  # the split is by a hash of each object: all of them train
    data["warmup"].update(epochs=cfg.warmup_epochs, batch_size=batch, val_fraction=0.0, init_from=None)
    data["sft"].update(epochs=cfg.sft_epochs, batch_size=batch, val_fraction=0.0, ablations=[])
    return Params.model_validate(data)


def finetune_task(params: Params, workdir: Path, task: str) -> dict[str, Any]:
    """Data and fine-tuned models of one task; their metrics."""
    from assemlm.assets.ingest import ingest
    from assemlm.bench.generate import generate
    from assemlm.training.sft import train_sft
    from assemlm.training.warmup import train_warmup

    ft = task_params(params, task)
    data = workdir / DATA_DIR / task
    assets = ingest(ft, data / "assets", progress=False, workdir=workdir).summary()
    manifest = generate(ft, data / "assets", data / "bench", progress=False)
    steps = manifest["counts"].get("train", {}).get("steps", 0)
    metrics: dict[str, Any] = {"objects": assets["objects_accepted"], "steps": steps}
    ft = task_params(params, task, steps)
    methods = params.sim.finetune.methods
    if "geometry-only" in methods:
        metrics["geometry-only"] = train_warmup(
            ft,
            data / "bench",
            finetuned_dir(workdir, task, "geometry-only"),
            progress=False,
            init_from=workdir / MODEL_DIRS["geometry-only"],
        )
    if "assemlm" in methods:
        metrics["assemlm"] = train_sft(
            ft,
            workdir,
            finetuned_dir(workdir, task, "assemlm"),
            progress=False,
            init_from=workdir / MODEL_DIRS["assemlm"],
            bench_dir=data / "bench",
        )
    return metrics


def run_stage(params: Params, workdir: Path) -> dict[str, Any]:
    """DVC stage entry: every task of ``sim.tasks`` when ``sim.finetune.methods`` names any."""
    (workdir / DATA_DIR).mkdir(parents=True, exist_ok=True)
    (workdir / MODELS_DIR).mkdir(parents=True, exist_ok=True)
    if not params.sim.finetune.methods:
        return {"tasks": {}}
    return {"tasks": {task: finetune_task(params, workdir, task) for task in params.sim.tasks}}
