"""``assemlm bench``: look into the AssemBench shards that ``assemlm generate`` writes.

    assemlm bench preview SAMPLE_ID [--bench data/bench] [--out PNG]
                        one PNG of a step: the manuals (three styles, before/after), the
                        clouds assembled in the canonical frame and as the model sees them,
                        both instructions and the label
    assemlm bench stats [--bench data/bench] [--json]
                        steps and objects per split, macro category and category, the
                        instructions' judge scores and rejections, the manifest's rejections

A sample id is ``<source>/<object_id>/<step:03d>``, e.g. ``procedural/chair_000/002`` (the
preview's file name, with ``__`` for ``/``, is accepted too). Errors (no bench, no shards, an
unknown id, an unreadable shard) raise :class:`BenchCommandError`, a ``ValueError``, which
``assemlm``'s ``main`` prints and turns into exit status 1. pyarrow and matplotlib are
imported by the command that needs them.
"""

from __future__ import annotations

import argparse
import difflib
import json
import math
import sys
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

#: The shards, relative to the workspace (``assemlm generate``), and where previews go.
DEFAULT_BENCH = "data/bench"
PREVIEW_DIR = "reports/bench_preview"
#: How many close ids an "unknown sample" error suggests.
CLOSEST = 5
#: Rows decoded at a time while ``preview`` seeks its row in a shard.
ROW_BATCH = 64
#: Columns ``stats`` reads (besides the instruction score/rejection columns).
ID_COLUMNS = ("split", "category", "macro_category", "object_id", "source")

err = Console(stderr=True)


class BenchCommandError(ValueError):
    """Bad input to an ``assemlm bench`` command; the message says what to do."""


# ----------------------------------------------------------------------------- shards
def bench_shards(bench: Path) -> dict[str, list]:
    """The shard files per split (splits in :data:`~assemlm.bench.splits.SPLITS` order,
    only those with shards). Raises :class:`BenchCommandError` when ``bench`` is not a
    folder or holds no shards."""
    from assemlm.bench.shards import split_shards
    from assemlm.bench.splits import SPLITS

    bench = Path(bench)
    if not bench.is_dir():
        raise BenchCommandError(f"no AssemBench at {bench}: run `assemlm generate` first (or pass --bench DIR)")
    shards = {split: split_shards(bench, split) for split in SPLITS}
    shards = {split: files for split, files in shards.items() if files}
    if not shards:
        raise BenchCommandError(
            f"{bench} holds no AssemBench shards (<split>-NNNNN-of-NNNNN.parquet): "
            f"run `assemlm generate` first (or pass --bench DIR)"
        )
    return shards


def _parquet(path: Path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        return pq.ParquetFile(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise BenchCommandError(f"{path}: not a readable Parquet shard: {exc}") from None


def _read(shard, path: Path, columns: list[str]):
    import pyarrow as pa

    missing = [c for c in columns if c not in shard.schema_arrow.names]
    if missing:
        raise BenchCommandError(f"{path}: not an AssemBench shard (no column {', '.join(missing)})")
    try:
        return shard.read(columns=columns)
    except (pa.ArrowInvalid, OSError) as exc:
        raise BenchCommandError(f"{path}: not a readable Parquet shard: {exc}") from None


def _row_at(shard, path: Path, index: int) -> dict[str, Any]:
    """Row ``index`` of a shard, decoding batches of :data:`ROW_BATCH` rows of its row group
    up to the one holding it (memory stays bounded however large the shard)."""
    import pyarrow as pa

    start = 0
    for group in range(shard.num_row_groups):
        rows = shard.metadata.row_group(group).num_rows
        if index < start + rows:
            break
        start += rows
    try:
        for batch in shard.iter_batches(batch_size=ROW_BATCH, row_groups=[group]):
            if index < start + batch.num_rows:
                return batch.slice(index - start, 1).to_pylist()[0]
            start += batch.num_rows
    except (pa.ArrowInvalid, OSError) as exc:
        raise BenchCommandError(f"{path}: not a readable Parquet shard: {exc}") from None
    raise BenchCommandError(f"{path}: row {index} is missing (a truncated shard?)")


def closest_ids(sample_id: str, ids: list[str], n: int = CLOSEST) -> list[str]:
    """Up to ``n`` ids close to ``sample_id``: the steps of the same object when it exists,
    else the steps of the closest objects (difflib), closest first."""
    by_object: dict[str, list[str]] = defaultdict(list)
    for i in ids:
        by_object[i.rsplit("/", 1)[0]].append(i)
    key = sample_id.rsplit("/", 1)[0]
    objects = [key] if key in by_object else difflib.get_close_matches(key, list(by_object), n=n, cutoff=0.0)
    candidates = [i for o in objects for i in by_object[o]]
    return difflib.get_close_matches(sample_id, candidates, n=n, cutoff=0.0)


def find_step(bench: Path, sample_id: str) -> dict[str, Any]:
    """The row of ``sample_id`` (a dict, as ``Table.to_pylist`` gives it) from any split's
    shards: each shard's ``sample_id`` column is read first, then only the row (see
    :func:`_row_at`). Raises :class:`BenchCommandError` naming close ids when there is none."""
    shards = bench_shards(bench)
    wanted = {sample_id, sample_id.replace("__", "/")}
    seen: list[str] = []
    for files in shards.values():
        for path in files:
            shard = _parquet(path)
            ids = _read(shard, path, ["sample_id"]).column(0).to_pylist()
            hit = next((i for i, s in enumerate(ids) if s in wanted), None)
            if hit is None:
                seen.extend(ids)
                continue
            return _row_at(shard, path, hit)
    close = closest_ids(sample_id, seen)
    hint = f"; closest: {', '.join(close)}" if close else ""
    raise BenchCommandError(
        f"unknown sample {sample_id!r} in {bench} (ids look like <source>/<object_id>/<step:03d>){hint}"
    )


# ----------------------------------------------------------------------------- stats
def _number(value: float) -> float | None:
    return None if value is None or math.isnan(value) else float(value)


def bench_stats(bench: Path) -> dict[str, Any]:
    """Counts of a bench, read from the small columns of every shard and ``manifest.json``.

    Returns a JSON-ready dict::

        splits        {split: {steps, objects, samples}}       (SPLITS order)
        total         {steps, objects, samples}
        macro         {macro: {split: steps, ..., "all": steps}}
        category      {category: {macro, objects, steps: {split: n, ..., "all": n}}}
        instructions  {kind: {steps, scored, mean_score, min_score, rejected}}
        manifest      {params_hash, content_hash, shards, rejected: {reason: steps}
                       (label_out_of_range, no_instruction, ...),
                       invalid_objects: [{object, reason}]}  or None without a manifest
        samples_per_step   styles x instruction kinds (the paper's samples = steps x this)
        warnings      [text]: shard/manifest disagreements, a missing manifest or columns

    Objects are counted as distinct (source, object_id).
    """
    import pyarrow.compute as pc

    from assemlm.bench.shards import INSTRUCTION_KINDS, STYLES, instruction_column

    bench = Path(bench)
    shards = bench_shards(bench)
    per_step = len(STYLES) * len(INSTRUCTION_KINDS)
    warnings: list[str] = []
    steps: Counter = Counter()
    objects: dict[str, set] = defaultdict(set)
    macro: dict[str, Counter] = defaultdict(Counter)
    category: dict[str, Counter] = defaultdict(Counter)
    category_macro: dict[str, set] = defaultdict(set)
    category_objects: dict[str, set] = defaultdict(set)
    inst = {k: {"steps": 0, "scored": 0, "score_sum": 0.0, "min_score": None, "rejected": 0} for k in INSTRUCTION_KINDS}
    missing_inst: set[str] = set()
    for file_split, files in shards.items():
        for path in files:
            shard = _parquet(path)
            names = set(shard.schema_arrow.names)
            extra = [
                c
                for k in INSTRUCTION_KINDS
                for c in (f"{instruction_column(k)}_score", f"{instruction_column(k)}_rejected")
                if c in names
            ]
            table = _read(shard, path, [*ID_COLUMNS, *extra])
            cols = {c: table.column(c).to_pylist() for c in ID_COLUMNS}
            stray = sum(split != file_split for split in cols["split"])
            if stray:
                warnings.append(f"{path.name}: {stray} row(s) of another split than {file_split!r}")
            for split, cat, mac, obj, src in zip(*(cols[c] for c in ID_COLUMNS)):
                steps[split] += 1
                objects[split].add((src, obj))
                macro[mac][split] += 1
                category[cat][split] += 1
                category_macro[cat].add(mac)
                category_objects[cat].add((src, obj))
            for kind in INSTRUCTION_KINDS:
                score_col, rejected_col = (f"{instruction_column(kind)}_{s}" for s in ("score", "rejected"))
                entry = inst[kind]
                if score_col not in names or rejected_col not in names:
                    missing_inst.add(kind)
                    continue
                scores = table.column(score_col)
                entry["steps"] += len(table)
                entry["scored"] += len(scores) - scores.null_count
                entry["score_sum"] += float(pc.sum(pc.cast(scores, "float64")).as_py() or 0.0)
                low = pc.min(scores).as_py()
                if low is not None:
                    entry["min_score"] = low if entry["min_score"] is None else min(entry["min_score"], low)
                entry["rejected"] += int(pc.sum(table.column(rejected_col)).as_py() or 0)
    for kind in sorted(missing_inst):
        warnings.append(f"some shards have no {instruction_column(kind)} score/rejected columns")

    split_order = [s for s in shards if steps[s]] + sorted(s for s in steps if s not in shards)
    splits = {s: {"steps": steps[s], "objects": len(objects[s]), "samples": steps[s] * per_step} for s in split_order}
    total_steps = sum(steps.values())
    stats: dict[str, Any] = {
        "bench": str(bench),
        "splits": splits,
        "total": {
            "steps": total_steps,
            "objects": len(set().union(*objects.values())),
            "samples": total_steps * per_step,
        },
        "macro": {m: {**{s: c[s] for s in split_order}, "all": sum(c.values())} for m, c in sorted(macro.items())},
        "category": {
            cat: {
                "macro": "/".join(sorted(category_macro[cat])),
                "objects": len(category_objects[cat]),
                "steps": {**{s: c[s] for s in split_order}, "all": sum(c.values())},
            }
            for cat, c in sorted(category.items())
        },
        "instructions": {
            kind: {
                "steps": e["steps"],
                "scored": e["scored"],
                "mean_score": _number(e["score_sum"] / e["scored"]) if e["scored"] else None,
                "min_score": _number(e["min_score"]),
                "rejected": e["rejected"],
            }
            for kind, e in inst.items()
        },
        "manifest": None,
        "samples_per_step": per_step,
        "warnings": warnings,
    }
    stats["manifest"] = _manifest_stats(bench, splits, warnings)
    return stats


def _manifest_stats(bench: Path, splits: dict[str, dict[str, int]], warnings: list[str]) -> dict[str, Any] | None:
    path = bench / "manifest.json"
    if not path.is_file():
        warnings.append(f"{path} is missing: rejection counts unknown")
        return None
    from assemlm.bench.shards import read_manifest
    from assemlm.fileio import file_sha256

    try:
        manifest = read_manifest(bench)
    except ValueError as exc:
        raise BenchCommandError(str(exc)) from None
    rejected = manifest.get("rejected", {})
    counts = manifest.get("counts", {})
    for split in sorted(set(counts) | set(splits)):
        for what in ("steps", "objects"):
            recorded, found = counts.get(split, {}).get(what, 0), splits.get(split, {}).get(what, 0)
            if recorded != found:
                warnings.append(f"manifest.json records {recorded} {what} in {split}, the shards hold {found}")
    listed = {s.get("file") for s in manifest.get("shards", [])}
    present = {p.name for p in bench.glob("*-*-of-*.parquet")}
    if listed != present:
        warnings.append(
            f"manifest.json lists {len(listed)} shards, {bench} holds {len(present)} "
            f"({len(listed - present)} missing, {len(present - listed)} not listed)"
        )
    for entry in manifest.get("shards", []):
        shard = bench / str(entry.get("file"))
        if shard.is_file() and file_sha256(shard) != entry.get("sha256"):
            warnings.append(f"{shard}: its sha256 differs from the one manifest.json records (changed since written)")
    return {
        "params_hash": manifest.get("params_hash"),
        "content_hash": manifest.get("content_hash"),
        "shards": len(manifest.get("shards", [])),
        "rejected": {k: int(v) for k, v in sorted(rejected.items()) if isinstance(v, int)},
        "invalid_objects": list(rejected.get("invalid_objects", [])),
    }


def stats_tables(stats: dict[str, Any]) -> list[Table]:
    """The rich tables ``assemlm bench stats`` prints."""
    splits = list(stats["splits"])
    total = stats["total"]
    out = []
    t = Table(title=f"AssemBench {stats['bench']}: splits", show_footer=True)
    t.add_column("split", footer="all")
    t.add_column("objects", footer=str(total["objects"]), justify="right")
    t.add_column("steps", footer=str(total["steps"]), justify="right")
    t.add_column(f"samples (steps x {stats['samples_per_step']})", footer=str(total["samples"]), justify="right")
    for split, c in stats["splits"].items():
        t.add_row(split, str(c["objects"]), str(c["steps"]), str(c["samples"]))
    out.append(t)

    t = Table(title="steps per macro category", show_footer=True)
    t.add_column("macro", footer="all")
    for s in [*splits, "all"]:
        t.add_column(s, footer=str(stats["splits"][s]["steps"] if s != "all" else total["steps"]), justify="right")
    for m, c in stats["macro"].items():
        t.add_row(m, *(str(c[s]) for s in [*splits, "all"]))
    out.append(t)

    t = Table(title="steps per category", show_footer=True)
    t.add_column("category", footer=f"{len(stats['category'])} categories", no_wrap=True)
    t.add_column("macro", no_wrap=True)
    t.add_column("objects", footer=str(total["objects"]), justify="right")
    for s in [*splits, "all"]:
        t.add_column(s, footer=str(stats["splits"][s]["steps"] if s != "all" else total["steps"]), justify="right")
    for cat, c in stats["category"].items():
        t.add_row(cat, c["macro"], str(c["objects"]), *(str(c["steps"][s]) for s in [*splits, "all"]))
    out.append(t)

    t = Table(title="instructions (judge)")
    for col in ("kind", "steps", "mean score", "min score", "rejected candidates"):
        t.add_column(col, justify="left" if col == "kind" else "right")
    for kind, c in stats["instructions"].items():
        fmt = lambda v: "n/a" if v is None else f"{v:.3f}"  # noqa: E731
        t.add_row(kind, str(c["steps"]), fmt(c["mean_score"]), fmt(c["min_score"]), str(c["rejected"]))
    out.append(t)

    m = stats["manifest"]
    if m is not None:
        t = Table(title="manifest.json", show_header=False)
        t.add_column("key")
        t.add_column("value", overflow="fold")
        t.add_row("params hash", str(m["params_hash"]))
        t.add_row("content hash", str(m["content_hash"]))
        t.add_row("shards", str(m["shards"]))
        for what, count in m["rejected"].items():  # label_out_of_range, no_instruction, ...
            t.add_row(f"rejected steps: {what.replace('_', ' ')}", str(count))
        t.add_row("rejected: invalid objects", str(len(m["invalid_objects"])))
        for o in m["invalid_objects"]:
            t.add_row(f"  {o.get('object', '?')}", str(o.get("reason", "")))
        out.append(t)
    return out


def cmd_stats(args: argparse.Namespace) -> int:
    stats = bench_stats(Path(args.bench))
    if args.json:
        sys.stdout.write(json.dumps(stats, indent=2) + "\n")
        return 0
    console = Console(width=max(Console().width, 120))  # room for a full hash
    for table in stats_tables(stats):
        console.print(table)
    for warning in stats["warnings"]:
        err.print(f"[yellow]warning:[/yellow] {warning}", highlight=False)
    return 0


# ----------------------------------------------------------------------------- preview
def cmd_preview(args: argparse.Namespace) -> int:
    from assemlm.bench.preview import preview_filename, render_step_preview

    row = find_step(Path(args.bench), args.sample_id)
    out = Path(args.out) if args.out else Path(PREVIEW_DIR) / preview_filename(row["sample_id"])
    render_step_preview(row, out)
    print(f"wrote {out}")
    return 0


# ----------------------------------------------------------------------------- parser
def add_bench_commands(parser: argparse.ArgumentParser) -> None:
    """Fill the ``bench`` sub-command parser of ``assemlm`` (preview, stats)."""
    parser.description = __doc__.split("\n\n")[0]
    sub = parser.add_subparsers(dest="bench_command", required=True)

    p = sub.add_parser("preview", help="PNG of one step: manuals, clouds, instructions, label")
    p.add_argument("sample_id", help="<source>/<object_id>/<step:03d>, e.g. procedural/chair_000/002")
    p.add_argument("--bench", default=DEFAULT_BENCH, help=f"shard folder (default: {DEFAULT_BENCH})")
    p.add_argument("--out", help=f"PNG to write (default: {PREVIEW_DIR}/<source>__<object_id>__<step>.png)")
    p.set_defaults(func=cmd_preview)

    p = sub.add_parser("stats", help="counts per split, category and macro; judge scores; rejections")
    p.add_argument("--bench", default=DEFAULT_BENCH, help=f"shard folder (default: {DEFAULT_BENCH})")
    p.add_argument("--json", action="store_true", help="print the counts as JSON")
    p.set_defaults(func=cmd_stats)
