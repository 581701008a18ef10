"""One figure per replayed episode: the TCP's path in 3D (base frame), the wrench in the TCP
frame against time with the steps' starts and ends marked, and the gripper's width."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from assemlm.replay.episodes import Episode  # noqa: E402
from assemlm.replay.series import Series  # noqa: E402


def _seconds(stamps, start_ns: int) -> np.ndarray:
    return (np.asarray(stamps, dtype=np.float64) - start_ns) / 1e9


def _mark_steps(ax, episode: Episode) -> None:
    for step in episode.steps:
        ax.axvline((step.start_ns - episode.start_ns) / 1e9, color="tab:green", lw=0.8, ls="--")
        if step.end_ns is not None:
            colour = "tab:blue" if step.success else "tab:red"
            ax.axvline((step.end_ns - episode.start_ns) / 1e9, color=colour, lw=0.8)


def episode_figure(episode: Episode, series: Series, out: Path) -> Path:
    """Write the episode's figure to the PNG ``out``."""
    figure = plt.figure(figsize=(12, 3.6), dpi=80)
    path = figure.add_subplot(1, 3, 1, projection="3d")
    if series.tcp[1]:
        xyz = np.asarray(series.tcp[1])[:, :3]
        path.plot(*xyz.T, lw=1)
        path.scatter(*xyz[0], color="tab:green", s=12)
        path.scatter(*xyz[-1], color="tab:red", s=12)
    path.set(title="TCP path (m, base frame)", xlabel="x", ylabel="y", zlabel="z")
    wrench = figure.add_subplot(1, 3, 2)
    if series.wrench[1]:
        values = np.asarray(series.wrench[1])
        for k, name in enumerate(("Fx", "Fy", "Fz")):
            wrench.plot(_seconds(series.wrench[0], episode.start_ns), values[:, k], lw=0.8, label=name)
        wrench.legend(fontsize=7)
    _mark_steps(wrench, episode)
    wrench.set(title="wrench in TCP (N); steps: start --, end |", xlabel="s")
    gripper = figure.add_subplot(1, 3, 3)
    if series.gripper[1]:
        gripper.plot(_seconds(series.gripper[0], episode.start_ns), 1000 * np.asarray(series.gripper[1]), lw=1)
    _mark_steps(gripper, episode)
    gripper.set(title="gripper width (mm)", xlabel="s")
    outcome = "success" if episode.success else "failure"
    figure.suptitle(
        f"{episode.task} / {episode.method} / seed {episode.seed}: {outcome} "
        f"({episode.steps_done}/{episode.steps_planned} steps)",
        fontsize=10,
    )
    figure.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out)
    plt.close(figure)
    return out
