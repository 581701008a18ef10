"""Pictures of twin trials: a strip of frames (start, above the predicted pose, inserted,
final) per step for one success and one failure per task, and an animated GIF of a trial.
A pictured trial is run again (the same seed gives the same trial).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from assemlm.bullet import pb
from assemlm.config import SimConfig
from assemlm.sim.convex import ConvexCache
from assemlm.twin.prompts import StepPrompt
from assemlm.twin.tasks import Task
from assemlm.twin.trial import PHASES, Method, Observer, TrialResult, run_trial
from assemlm.twin.world import TwinWorld

FRAME_PX = 240
GIF_PX = 160
#: One GIF frame every this many simulation steps.
GIF_EVERY = 12


def render(world: TwinWorld, task: Task, px: int = FRAME_PX) -> np.ndarray:
    """(px, px, 3) uint8: the task's object seen from the front right, the gripper above it."""
    size = task.size_m
    target = [0.0, 0.0, 0.6 * size + 0.05]
    view = pb.computeViewMatrixFromYawPitchRoll(target, 1.8 * size + 0.3, 50.0, -22.0, 0.0, 2)
    projection = pb.computeProjectionMatrixFOV(45.0, 1.0, 0.01, 10.0)
    _, _, rgba, _, _ = world.call(pb.getCameraImage, px, px, view, projection, renderer=pb.ER_TINY_RENDERER)
    return np.asarray(rgba, dtype=np.uint8).reshape(px, px, 4)[:, :, :3]


class Camera(Observer):
    """Frames at every phase, and every ``gif_every`` steps when ``gif_every``."""

    def __init__(self, world: TwinWorld, task: Task, gif_every: int = 0):
        self.world, self.task, self.gif_every = world, task, gif_every
        self.phases: list[tuple[str, int, np.ndarray]] = []
        self.gif: list[np.ndarray] = []
        self._steps = 0

    def on_step(self) -> None:
        self._steps += 1
        if self.gif_every and self._steps % self.gif_every == 0:
            self.gif.append(render(self.world, self.task, GIF_PX))

    def on_phase(self, phase: str, step: int, part: int) -> None:
        self.phases.append((phase, step, render(self.world, self.task)))


def filmed_trial(
    task: Task,
    seed: int,
    name: str,
    method: Method,
    prompts: list[StepPrompt],
    cfg: SimConfig,
    points: int,
    cache: ConvexCache,
    urdf_dir: Path,
    gif_every: int = 0,
) -> tuple[TrialResult, Camera]:
    with TwinWorld([m for _, m in task.parts], cache, cfg, urdf_dir) as world:
        camera = Camera(world, task, gif_every)
        return run_trial(task, seed, name, method, world, cfg, points, camera, prompts), camera


def _captioned(image: np.ndarray, text: str) -> Image.Image:
    out = Image.fromarray(image)
    ImageDraw.Draw(out).text((4, 4), text, fill=(0, 0, 0))
    return out


def strip(rows: list[tuple[str, Camera]]) -> Image.Image:
    """A row per step of each trial (its label), a column per phase."""
    lines = [
        (label, step, [(phase, image) for phase, k, image in camera.phases if k == step])
        for label, camera in rows
        for step in dict.fromkeys(k for _, k, _ in camera.phases)
    ]
    sheet = Image.new("RGB", (len(PHASES) * FRAME_PX, len(lines) * FRAME_PX), "white")
    for r, (label, step, frames) in enumerate(lines):
        for phase, image in frames:
            caption = f"{label}\nstep {step + 1}: {phase}"
            sheet.paste(_captioned(image, caption), (PHASES.index(phase) * FRAME_PX, r * FRAME_PX))
    return sheet


def write_gif(frames: list[np.ndarray], path: Path, frame_s: float) -> None:
    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 * frame_s), loop=0)


def task_pictures(
    task: Task,
    rows: list[dict],
    methods: dict[str, Method],
    prompts: list[StepPrompt],
    cfg: SimConfig,
    points: int,
    cache: ConvexCache,
    urdf_dir: Path,
    out_dir: Path,
) -> list[Path]:
    """``<task>-strip.png`` (the first success and the first failure among ``rows``, the
    task's finished trials) and ``<task>.gif`` (the success, else the failure)."""
    picked = [next((r for r in rows if r["success"] == wanted), None) for wanted in (True, False)]
    filmed = []
    for k, row in enumerate(r for r in picked if r is not None):
        result, camera = filmed_trial(
            task,
            row["seed"],
            row["method"],
            methods[row["method"]],
            prompts,
            cfg,
            points,
            cache,
            urdf_dir,
            GIF_EVERY if k == 0 else 0,
        )
        outcome = "success" if result.success else f"failure ({result.steps[-1].reason})"
        filmed.append((f"{row['method']} seed {row['seed']} {outcome}", camera))
    if not filmed:
        return []
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"{task.name}-strip.png", out_dir / f"{task.name}.gif"]
    strip(filmed).save(paths[0])
    write_gif(filmed[0][1].gif, paths[1], GIF_EVERY * cfg.time_step_s)
    return paths
