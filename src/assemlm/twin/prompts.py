"""The manuals and instructions of a twin task's steps, made as AssemBench makes them
(:mod:`assemlm.bench`) for the task's object in its canonical frame: per step the manual before
and after it (``sft.manual_style``, ``bench.manual_size`` px, from the generator's renderer)
and the ``sft.instruction`` kind of instruction (rejection-sampled from the step's geometry).
They are the manual and text a model of AssemLM's kind reads, and every trial records them.
"""

from __future__ import annotations

from dataclasses import dataclass

from assemlm.assets.procedural import GENERATORS
from assemlm.bench.generate import part_clouds, step_instructions
from assemlm.bench.instructions import StepGeometry
from assemlm.bench.render import manual_steps
from assemlm.bench.shards import instruction_column
from assemlm.config import Params
from assemlm.twin.tasks import Task


@dataclass(frozen=True)
class StepPrompt:
    """One step's manual images (PNG bytes) and instruction."""

    before_png: bytes
    after_png: bytes
    instruction: str


def task_prompts(task: Task, params: Params) -> list[StepPrompt]:
    """One :class:`StepPrompt` per step of ``task`` (``task.steps`` order)."""
    canonical = task.canonical.matrix()
    names = [name for name, _ in task.parts]
    meshes = [mesh.copy().apply_transform(canonical) for _, mesh in task.parts]
    order = [0, *task.steps]
    manuals = manual_steps(meshes, order, params.bench.manual_size)
    _, clouds = part_clouds(meshes, params, "twin", task.name)
    macro = GENERATORS[task.name].macro_category
    prompts = []
    for k in range(1, len(order)):
        geometry = StepGeometry(
            names[order[k]],
            clouds[order[k]],
            [(names[i], clouds[i]) for i in order[:k]],
            task.name,
            macro,
            tau=params.assets.contact_tau,
        )
        columns = step_instructions(geometry, params, ("twin", task.name, k))
        if columns is None:
            raise ValueError(f"{task.name}: step {k}: every instruction candidate was rejected")
        images = manuals[k].images
        style = params.sft.manual_style
        prompts.append(
            StepPrompt(
                images["before"][style], images["after"][style], columns[instruction_column(params.sft.instruction)]
            )
        )
    return prompts
