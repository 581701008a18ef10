"""The preview figure of one AssemBench step (``assemlm bench preview``): a look at a row.

One PNG, exactly :data:`DEFAULT_SIZE` pixels (or the size asked for):

- left, a 2 x 3 grid of the manual images: rows *before* / *after* the step, columns
  Freestyle / Non-Freestyle / Lineart (:data:`assemlm.bench.shards.STYLES`), each drawn
  pixel for pixel (nearest-neighbour scaling, so the stored colours appear unchanged);
- right, top: (a) both clouds brought back to the canonical frame with
  :func:`~assemlm.geometry.perturb.to_canonical` (the moving part assembled on the fixed
  ones): fixed grey, moving in :data:`ACCENT`;
- right, bottom: (b) the clouds as the model sees them, the stored ``fixed_cloud`` and
  ``moving_cloud`` side by side, each in its own perturbed frame;
- bottom: a text block with the precise and the vague instruction (judge score and the
  number of rejected candidates), and the step's ids: category / macro, split, step k of
  n, the moving and fixed part names, the 9D pose label and its bins.

matplotlib's object API on an Agg canvas only (no pyplot state); the PNG is written through
a temporary sibling and a rename. A row from a shard without the image or instruction
columns still renders (the panels say what is missing).
"""

from __future__ import annotations

import re
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from assemlm.bench import shards
from assemlm.bench.shards import INSTRUCTION_KINDS, MANUAL_STATES, STYLES, instruction_column, manual_column
from assemlm.fileio import temporary_sibling
from assemlm.geometry.perturb import to_canonical

#: Figure size in pixels (width, height) and resolution.
DEFAULT_SIZE = (1600, 1000)
DPI = 100
#: Column titles of the manual grid, in :data:`STYLES` order.
STYLE_TITLES = {"freestyle": "Freestyle", "non_freestyle": "Non-Freestyle", "lineart": "Lineart"}
#: Cloud colours: the fixed parts grey, the moving part in the manuals' accent orange.
FIXED_GREY = "#8c8c8c"
ACCENT = "#f26b14"
#: Camera of the 3D panels (degrees): front-right, from above (front is -y).
ELEVATION_DEG, AZIMUTH_DEG = 24.0, -58.0
#: Scatter marker area (points^2).
MARKER = 4.0
#: Text block: characters per line of an instruction, of the part list, and their line caps.
INSTRUCTION_WIDTH, INSTRUCTION_LINES = 120, 3
PARTS_WIDTH, PARTS_LINES = 64, 3
#: Longest part name in the legend of panel (a).
LEGEND_NAME = 40


def decode_png(data: bytes | None) -> np.ndarray | None:
    """(H, W, 3) uint8 RGB of PNG bytes (:func:`~assemlm.bench.shards.decode_png`); ``None``
    for no image."""
    return shards.decode_png(data) if data else None


def preview_filename(sample_id: str) -> str:
    """``"procedural/chair_000/002"`` -> ``"procedural__chair_000__002.png"``."""
    return sample_id.replace("/", "__") + ".png"


def _matrix(row: Mapping[str, Any], key: str, shape: tuple[int, ...]) -> np.ndarray:
    return np.asarray(row[key], dtype=np.float64).reshape(shape)


def canonical_clouds(row: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The fixed and moving clouds of a row back in the canonical frame, assembled:
    ``to_canonical(X, A, b)`` with each cloud's own (A, b)."""
    fixed = to_canonical(_matrix(row, "fixed_cloud", (-1, 3)), _matrix(row, "A_f", (3, 3)), _matrix(row, "b_f", (3,)))
    moving = to_canonical(_matrix(row, "moving_cloud", (-1, 3)), _matrix(row, "A_m", (3, 3)), _matrix(row, "b_m", (3,)))
    return fixed, moving


# ----------------------------------------------------------------------------- panels
def _manual_panel(ax, image: np.ndarray | None, title: str) -> None:
    if image is None:
        ax.text(0.5, 0.5, "no image", ha="center", va="center", color="#999999", transform=ax.transAxes)
    else:
        ax.imshow(image, interpolation="nearest", resample=False)
    ax.set_xticks([])
    ax.set_yticks([])
    for spine in ax.spines.values():
        spine.set_color("#cccccc")
    ax.set_title(title, fontsize=10)


def _scatter_panel(ax, clouds: Sequence[tuple[np.ndarray, str]], title: str) -> None:
    """Draw the clouds (points, colour), one scale on all axes, the box around them all."""
    for points, colour in clouds:
        ax.scatter(points[:, 0], points[:, 1], points[:, 2], s=MARKER, c=colour, depthshade=False, linewidths=0)
    every = np.concatenate([p for p, _ in clouds])
    lo, hi = every.min(axis=0), every.max(axis=0)
    sides = np.maximum(hi - lo, 0.1 * float((hi - lo).max()) + 1e-9)  # flat clouds too
    centre = (lo + hi) / 2
    for axis, set_lim in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        set_lim(centre[axis] - sides[axis] / 2, centre[axis] + sides[axis] / 2)
    ax.set_box_aspect(tuple(sides), zoom=0.9)  # one scale on all axes
    ax.locator_params(nbins=3)
    ax.view_init(elev=ELEVATION_DEG, azim=AZIMUTH_DEG)
    ax.set_proj_type("ortho")
    ax.tick_params(labelsize=6, pad=0)
    ax.set_title(title, fontsize=10)


def _wrapped(text: str, width: int, lines: int, indent: str = "") -> str:
    """``text`` filled to ``width`` characters, at most ``lines`` lines (then " …"); runs of
    ASCII whitespace become one space, no-break spaces stay (and do not break)."""
    flat = re.sub(r"[ \t\r\n\f\v]+", " ", str(text)).strip()
    return textwrap.fill(
        flat, width=width, max_lines=lines, placeholder=" …", initial_indent=indent, subsequent_indent=indent
    )


def _clipped(text: str, width: int) -> str:
    return text if len(text) <= width else text[: width - 1] + "…"


def instruction_lines(row: Mapping[str, Any]) -> str:
    """The left half of the text block: each instruction kind, its score and rejections."""
    blocks = []
    for kind in INSTRUCTION_KINDS:
        col = instruction_column(kind)
        text, score, rejected = row.get(col), row.get(f"{col}_score"), row.get(f"{col}_rejected")
        score_text = "n/a" if score is None else f"{score:.2f}"
        rejected_text = "n/a" if rejected is None else f"{rejected} candidate{'' if rejected == 1 else 's'}"
        head = f"{kind.capitalize()} instruction   (judge score {score_text}; rejected: {rejected_text})"
        body = _wrapped(text, INSTRUCTION_WIDTH, INSTRUCTION_LINES, "    ") if text else "    (none)"
        blocks.append(f"{head}\n{body}")
    return "\n\n".join(blocks)


def _vector(values: Sequence[float]) -> str:
    return "[" + ", ".join(f"{v:+.3f}" for v in values) + "]"


def info_lines(row: Mapping[str, Any]) -> str:
    """The right half of the text block: ids, the parts and the pose label."""
    pose9 = np.asarray(row["pose9"], dtype=np.float64)
    nbsp = "\u00a0"  # keeps "[i] name" on one line when the list wraps
    fixed = ", ".join(f"[{i}]{nbsp}{n}" for i, n in zip(row["fixed_parts"], row["fixed_part_names"]))
    indent = "\n" + " " * 10
    lines = [
        _clipped(f"category  {row['category']}  ({row['macro_category']})", PARTS_WIDTH + 10),
        _clipped(f"object    {row['source']}/{row['object_id']}   split {row['split']}", PARTS_WIDTH + 10),
        f"step      {row['step']} of {row['n_steps']}   seed {row['seed']}",
        "moving    " + _wrapped(f"[{row['moving_part']}]{nbsp}{row['moving_part_name']}", PARTS_WIDTH, 1),
        "fixed     " + _wrapped(fixed, PARTS_WIDTH, PARTS_LINES).replace("\n", indent),
        f"pose9 t   {_vector(pose9[:3])}",
        f"      R:0 {_vector(pose9[3:6])}",
        f"      R:1 {_vector(pose9[6:9])}",
        f"bins      {list(row['pose_bins'])}",
    ]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- figure
def preview_figure(row: Mapping[str, Any], size: tuple[int, int] = DEFAULT_SIZE) -> Figure:
    """The preview figure of one step row (a dict as ``pyarrow.Table.to_pylist`` gives it),
    ``size`` = (width, height) pixels, on an Agg canvas. A manual panel's axes has the gid of
    its column (``manual_before_freestyle``, ...)."""
    width, height = size
    if width < 800 or height < 600:
        raise ValueError(f"preview size {width}x{height} px is too small (at least 800x600)")
    figure = Figure(figsize=(width / DPI, height / DPI), dpi=DPI)
    FigureCanvasAgg(figure)
    grid = figure.add_gridspec(
        3,
        5,
        height_ratios=(1.0, 1.0, 0.75),
        width_ratios=(1, 1, 1, 1.05, 1.05),
        left=0.015,
        right=0.99,
        top=0.9,
        bottom=0.01,
        wspace=0.06,
        hspace=0.14,
    )
    k = row["step"]
    for r, state in enumerate(MANUAL_STATES):
        for c, style in enumerate(STYLES):
            image = decode_png(row.get(manual_column(state, style)))
            ax = figure.add_subplot(grid[r, c], gid=manual_column(state, style))
            _manual_panel(ax, image, f"{STYLE_TITLES[style]} · {state} step {k}")

    fixed_c, moving_c = canonical_clouds(row)
    ax = figure.add_subplot(grid[0, 3:5], projection="3d")
    _scatter_panel(
        ax, [(fixed_c, FIXED_GREY), (moving_c, ACCENT)], "(a) canonical frame, assembled\n(to_canonical of both inputs)"
    )
    ax.legend(
        handles=[
            Line2D([], [], marker="o", ls="", color=FIXED_GREY, label=f"fixed: {len(row['fixed_parts'])} part(s)"),
            Line2D(
                [],
                [],
                marker="o",
                ls="",
                color=ACCENT,
                label=f"moving: {_clipped(row['moving_part_name'], LEGEND_NAME)}",
            ),
        ],
        loc="upper left",
        fontsize=8,
        frameon=False,
    )
    X_f = _matrix(row, "fixed_cloud", (-1, 3))
    X_m = _matrix(row, "moving_cloud", (-1, 3))
    _scatter_panel(
        figure.add_subplot(grid[1, 3], projection="3d"),
        [(X_f, FIXED_GREY)],
        f"(b) as the model sees it, own frame:\nfixed X_f ({len(X_f)} points)",
    )
    _scatter_panel(
        figure.add_subplot(grid[1, 4], projection="3d"),
        [(X_m, ACCENT)],
        f"(b) as the model sees it, own frame:\nmoving X_m ({len(X_m)} points)",
    )

    text_ax = figure.add_subplot(grid[2, :])
    text_ax.set_axis_off()
    text_ax.text(
        0.0,
        0.97,
        instruction_lines(row),
        va="top",
        ha="left",
        fontsize=10,
        transform=text_ax.transAxes,
        linespacing=1.35,
    )
    text_ax.text(
        0.6,
        0.97,
        info_lines(row),
        va="top",
        ha="left",
        fontsize=9,
        family="monospace",
        transform=text_ax.transAxes,
        linespacing=1.35,
    )
    figure.suptitle(
        f"{row['sample_id']}   ·   {row['category']} ({row['macro_category']})   ·   step {k} of {row['n_steps']}",
        fontsize=13,
    )
    return figure


def render_step_preview(row: Mapping[str, Any], out: Path, size: tuple[int, int] = DEFAULT_SIZE) -> Path:
    """Write :func:`preview_figure` of ``row`` to the PNG ``out``, exactly ``size`` pixels;
    parent folders are created and the file appears atomically (a temporary sibling, then a
    rename). Returns ``out``."""
    figure = preview_figure(row, size)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(out)
    try:
        figure.savefig(tmp, format="png", dpi=DPI)
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    return out
