"""``assemlm assets``: look into the asset store and fetch source inputs.

    assemlm assets list [--store data/assets]
                        a table of the stored objects by source and category
    assemlm assets preview OBJECT_ID [--source S] [--out PNG] [--size WxH] [--store data/assets]
                        a PNG of the object assembled and exploded, one colour per part
    assemlm assets fetch ADAPTER [--path data/raw/ADAPTER] [-O KEY=VALUE ...]
                        let a source adapter obtain its inputs (most have nothing to fetch)

Errors (a missing store, an unknown object or adapter, an adapter that cannot fetch) raise
:class:`AssetsCommandError` or the adapter's ``AdapterError``, both ``ValueError`` s, which
``assemlm``'s ``main`` prints and turns into exit status 1. The heavy modules (trimesh,
matplotlib, the adapters) are imported by the command that needs them.
"""

from __future__ import annotations

import argparse
import difflib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import yaml
from rich.console import Console
from rich.table import Table

#: The store and the raw inputs, relative to the workspace (DESIGN 7; ``assemlm ingest``).
DEFAULT_STORE = "data/assets"
RAW_DIR = "data/raw"
#: How many close ids an "unknown object" error suggests.
CLOSEST = 5


class AssetsCommandError(ValueError):
    """Bad input to an ``assemlm assets`` command; the message says what to do."""


# ----------------------------------------------------------------------------- store
@dataclass(frozen=True)
class StoredObject:
    """One object of the store as ``list`` and ``preview`` need it (from ``object.json``)."""

    path: Path
    source: str
    object_id: str
    category: str
    macro_category: str
    n_parts: int


def stored_objects(store: Path) -> list[StoredObject]:
    """Every object of the store at ``store`` (sorted by source, id). Raises
    :class:`AssetsCommandError` when there is no store or it holds no objects."""
    from assemlm.assets.store import iter_object_dirs, read_record

    store = Path(store)
    if not store.is_dir():
        raise AssetsCommandError(f"no asset store at {store}: run `assemlm ingest` first")
    objects = []
    for path in iter_object_dirs(store):
        record = read_record(path)
        objects.append(
            StoredObject(path, record.source, record.id, record.category, record.macro_category, len(record.parts))
        )
    if not objects:
        raise AssetsCommandError(f"the asset store at {store} holds no objects: run `assemlm ingest`")
    return objects


def find_object(objects: list[StoredObject], object_id: str, source: str | None) -> StoredObject:
    """The stored object ``object_id`` (of ``source`` when given). Raises
    :class:`AssetsCommandError` listing the closest ids when there is none, and the sources
    when the id is in several."""
    matches = [o for o in objects if o.object_id == object_id and source in (None, o.source)]
    if len(matches) == 1:
        return matches[0]
    if len(matches) > 1:
        sources = ", ".join(o.source for o in matches)
        raise AssetsCommandError(f"object {object_id!r} is in several sources ({sources}): pass --source")
    where = f" in source {source!r}" if source else ""
    candidates = sorted({o.object_id for o in objects if source in (None, o.source)})
    closest = difflib.get_close_matches(object_id, candidates, n=CLOSEST, cutoff=0.0)
    hint = f"; closest: {', '.join(closest)}" if closest else ""
    raise AssetsCommandError(f"unknown object {object_id!r}{where}{hint}")


# ----------------------------------------------------------------------------- list
@dataclass(frozen=True)
class CategoryRow:
    source: str
    category: str
    macro_category: str
    objects: int
    parts: int


def category_rows(objects: Iterable[StoredObject]) -> list[CategoryRow]:
    """Objects and parts per (source, category), sorted; a category's macro is its objects'
    (several are joined with '/', which a store should never need)."""
    groups: dict[tuple[str, str], list[StoredObject]] = {}
    for obj in objects:
        groups.setdefault((obj.source, obj.category), []).append(obj)
    return [
        CategoryRow(
            source,
            category,
            "/".join(sorted({o.macro_category for o in group})),
            len(group),
            sum(o.n_parts for o in group),
        )
        for (source, category), group in sorted(groups.items())
    ]


def category_table(rows: list[CategoryRow], store: Path) -> Table:
    """The rich table ``assemlm assets list`` prints, with a total row."""
    table = Table(title=f"Asset store {store}", show_footer=True)
    table.add_column("source", footer="all", no_wrap=True)
    table.add_column("category", footer=f"{len(rows)} categories", no_wrap=True)
    table.add_column("macro", no_wrap=True)
    table.add_column("objects", footer=str(sum(r.objects for r in rows)), justify="right")
    table.add_column("parts", footer=str(sum(r.parts for r in rows)), justify="right")
    for r in rows:
        table.add_row(r.source, r.category, r.macro_category, str(r.objects), str(r.parts))
    return table


def cmd_list(args: argparse.Namespace) -> int:
    store = Path(args.store)
    Console(width=max(Console().width, 100)).print(category_table(category_rows(stored_objects(store)), store))
    return 0


# ----------------------------------------------------------------------------- preview
def parse_size(text: str) -> tuple[int, int]:
    """``"1200x600"`` -> ``(1200, 600)`` (width, height in pixels), for argparse."""
    width, sep, height = text.lower().partition("x")
    if not sep or not width.isdigit() or not height.isdigit():
        raise argparse.ArgumentTypeError(f"size {text!r}: expected WIDTHxHEIGHT in pixels, e.g. 1200x600")
    return int(width), int(height)


def cmd_preview(args: argparse.Namespace) -> int:
    from assemlm.assets.preview import render_preview
    from assemlm.assets.store import read_object

    obj = find_object(stored_objects(Path(args.store)), args.object_id, args.source)
    record, meshes = read_object(obj.path)
    out = Path(args.out) if args.out else Path(f"{record.id}.png")
    title = f"{record.id}  ({record.source}, {record.category}, {record.macro_category}, {len(meshes)} parts)"
    render_preview(meshes, [p.name for p in record.parts], out, size=args.size, title=title)
    print(f"wrote {out}")
    return 0


# ----------------------------------------------------------------------------- fetch
def parse_option(text: str) -> tuple[str, object]:
    """``"version=2"`` -> ``("version", 2)``; the value is read as YAML."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"option {text!r}: expected KEY=VALUE")
    return key.strip(), yaml.safe_load(value)


def cmd_fetch(args: argparse.Namespace) -> int:
    from assemlm.assets.adapters import ADAPTERS

    adapter = ADAPTERS.get(args.adapter)
    if adapter is None:
        raise AssetsCommandError(f"unknown adapter {args.adapter!r}; registered: {', '.join(sorted(ADAPTERS))}")
    root = Path(args.path) if args.path else Path(RAW_DIR) / adapter.name
    written = adapter.fetch(root, adapter.options(dict(args.option)))
    for path in written:
        size = Path(path).stat().st_size if Path(path).is_file() else 0
        print(f"{path}  ({size} bytes)")
    print(f"{adapter.name}: {len(written)} files under {root}")
    return 0


# ----------------------------------------------------------------------------- parser
def add_assets_commands(parser: argparse.ArgumentParser) -> None:
    """Fill the ``assets`` sub-command parser of ``assemlm`` (list, preview, fetch)."""
    parser.description = __doc__.split("\n\n")[0]
    sub = parser.add_subparsers(dest="assets_command", required=True)

    p = sub.add_parser("list", help="objects and parts per source and category")
    p.add_argument("--store", default=DEFAULT_STORE, help=f"asset store (default: {DEFAULT_STORE})")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("preview", help="PNG of one object, assembled and exploded")
    p.add_argument("object_id")
    p.add_argument("--source", help="the object's source, when its id is in several")
    p.add_argument("--out", help="PNG to write (default: ./<object_id>.png)")
    p.add_argument("--size", type=parse_size, default="1200x600", help="WIDTHxHEIGHT in pixels")
    p.add_argument("--store", default=DEFAULT_STORE, help=f"asset store (default: {DEFAULT_STORE})")
    p.set_defaults(func=cmd_preview)

    p = sub.add_parser("fetch", help="let an adapter obtain its source inputs")
    p.add_argument("adapter")
    p.add_argument("--path", help=f"where to put them (default: {RAW_DIR}/<adapter>)")
    p.add_argument(
        "-O",
        "--option",
        action="append",
        type=parse_option,
        default=[],
        metavar="KEY=VALUE",
        help="an adapter option (value read as YAML)",
    )
    p.set_defaults(func=cmd_fetch)
