"""Peak memory of ingesting a decompression bomb or an oversized mesh file, against the peak of
ingesting one good object, measured in the same run (each ingest in a fresh interpreter).

Run: ``.venv/bin/python benchmarks/bench_bombs.py [--megabytes 200] [--unguarded]``.

Inputs, each a ``folder`` source of one good object plus the bad one:

- ``zip of zeros``: a part file of N MB of zero bytes, deflated (ratio ~1000);
- ``zip of vertex lines``: N MB of ``v 0 0 0`` lines, deflated (ratio ~400);
- ``plain OBJ``: the same N MB of vertex lines as a plain part file.

``--unguarded`` also runs each with the limits off (no ratio limit, no mesh file size limit):
what the same input cost before they existed.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import zipfile
from pathlib import Path

from timing import run_worker

BLOCK = 1 << 20


def unit_box(z: float) -> str:
    """OBJ text of a unit cube centred at (0, 0, z)."""
    import trimesh

    return trimesh.creation.box((1.0, 1.0, 1.0), trimesh.transformations.translation_matrix((0, 0, z))).export(
        file_type="obj"
    )


def write_good(folder: Path) -> None:
    """Two unit cubes, one on the other."""
    folder.mkdir(parents=True)
    (folder / "a.obj").write_text(unit_box(0.5))
    (folder / "b.obj").write_text(unit_box(1.5))


def write_bad(root: Path, kind: str, megabytes: int) -> None:
    block = bytes(BLOCK) if kind == "zeros" else b"v 0 0 0\n" * (BLOCK // 8)
    if kind == "plain":
        (root / "bad").mkdir()
        (root / "bad" / "a.obj").write_text(unit_box(0.5))
        with open(root / "bad" / "b.obj", "wb") as f:
            for _ in range(megabytes):
                f.write(block)
        return
    with zipfile.ZipFile(root / "bad.zip", "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("bad/a.obj", unit_box(0.5))
        with zf.open("bad/b.obj", "w", force_zip64=True) as f:
            for _ in range(megabytes):
                f.write(block)


def limits_off() -> None:
    """No ratio limit (the archive functions' ``max_ratio`` default, their last) and no mesh
    file size limit, for this process."""
    from assemlm.assets import archives, meshio

    meshio.MAX_MESH_BYTES = sys.maxsize
    for function in (archives.list_members, archives.extract_archive, archives.extracted.__wrapped__):
        function.__defaults__ = (*function.__defaults__[:-1], float("inf"))


def worker(root: Path, guarded: bool) -> None:
    if not guarded:
        limits_off()
    from assemlm.assets.ingest import ingest
    from assemlm.config import PROJECT_ROOT, load_params

    params = load_params(
        PROJECT_ROOT / "params.yaml",
        overrides={
            "assets.procedural.categories": [],
            "assets.workers": 1,
            "assets.sources": [{"adapter": "folder", "path": str(root / "input"), "source": "bench"}],
        },
    )
    report = ingest(params, root / "store", progress=False, workdir=root)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    reasons = [r.reason.replace(f"{root / 'input'}/", "")[:90] for r in report.rejected]
    print(json.dumps({"peak_mib": peak, "accepted": len(report.accepted), "reasons": reasons}))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--megabytes", type=int, default=200, help="size of the bad part file (MB)")
    parser.add_argument("--unguarded", action="store_true", help="also run each input with the limits off")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--root", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--guarded", choices=["yes", "no"], default="yes", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.root, args.guarded == "yes")
        return 0
    rows = []
    with tempfile.TemporaryDirectory(prefix="assemlm-bench-bombs-") as tmp:
        for kind, label in (("none", "good object only"), ("zeros", "zip of zeros"), ("text", "zip of vertex lines"),
                            ("plain", "plain OBJ")):  # fmt: skip
            root = Path(tmp) / kind
            write_good(root / "input" / "good")
            if kind != "none":
                write_bad(root / "input", kind, args.megabytes)
            for guarded in ("yes", "no") if args.unguarded and kind != "none" else ("yes",):
                result = run_worker(__file__, ["--root", str(root), "--guarded", guarded], f"{label} ({guarded})")
                rows.append((label, guarded == "yes", result))
    baseline = rows[0][2]["peak_mib"]
    print(f"| input ({args.megabytes} MB bad part) | limits | peak RSS (MiB) | / baseline | accepted | rejection |")
    print("|---|---|---:|---:|---:|---|")
    for label, guarded, r in rows:
        print(
            f"| {label} | {'on' if guarded else 'off'} | {r['peak_mib']:.0f} | {r['peak_mib'] / baseline:.2f} "
            f"| {r['accepted']} | {'; '.join(r['reasons']) or '-'} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
