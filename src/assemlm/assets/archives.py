"""Safe extraction of object archives: ``.zip``, ``.tar``, ``.tar.gz``/``.tgz``, ``.tar.bz2``,
``.tar.xz``.

An archive is checked member by member BEFORE anything is written, and extraction is refused
(:class:`ArchiveError`, naming the archive and the member) for any member that could write
outside the extraction folder or is not plain data:

- an absolute path (``/x``, ``C:\\x``), or a path with a ``..`` component;
- a symbolic or hard link whose target is absolute or leaves the folder (targets resolve
  against the link's own folder; hard-link targets are archive paths);
- a device, FIFO or other special file;
- more than ``max_members`` members or more than ``max_bytes`` of declared file content;
- a decompression bomb: declared content more than ``max_ratio`` times the archive's size on
  disk (checked only above ``RATIO_FREE_BYTES`` of content, where a bomb could matter).

The limits are checked from the listing, as it is read: a zip's central directory is read
without decompressing anything, and a tar is read header by header (a compressed tar streams
through the decompressor in small blocks), so a bomb is refused with flat memory, after reading
only the headers up to the member that crosses a limit.

Links that stay inside are never created as links: each is written as a copy of the regular
file it names (a link to a folder, to another link or to a missing member is refused), so no
later member can be written through a link. Only folders and regular files reach the disk.
"""

from __future__ import annotations

import posixpath
import shutil
import stat
import tarfile
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path, PureWindowsPath
from typing import IO, Literal

#: Recognized archive name endings (longest first, so ``.tar.gz`` wins over ``.gz``).
ARCHIVE_SUFFIXES = (".tar.bz2", ".tar.gz", ".tar.xz", ".tbz2", ".tgz", ".txz", ".tar", ".zip")
#: Default limits: members per archive, and total declared bytes of the regular files.
MAX_MEMBERS = 10_000
MAX_BYTES = 4 * 2**30
#: Default largest compression ratio: declared content bytes / archive bytes on disk. Mesh
#: text (OBJ, ASCII PLY) compresses 3-10x and binary meshes less; zeros deflate ~1000x.
MAX_RATIO = 100.0
#: Declared content below this many bytes is never refused for its ratio (harmless in memory,
#: and a tiny archive of regular text can exceed any ratio).
RATIO_FREE_BYTES = 2**20
#: Largest declared size of a zip symlink member (its content is the target path).
MAX_LINK_BYTES = 4096

MemberKind = Literal["file", "dir", "link"]


class ArchiveError(ValueError):
    """An archive that cannot be extracted safely; the message names the archive and member."""


@dataclass(frozen=True)
class Member:
    """One archive entry, normalized: ``name`` is a relative POSIX path without ``.`` or
    ``..``; ``target`` (links only) is the member name the link resolves to."""

    name: str
    kind: MemberKind
    size: int = 0
    target: str | None = None


# ----------------------------------------------------------------------------- names
def archive_suffix(path: Path) -> str | None:
    """The archive ending of ``path`` (lower case) or ``None`` when it is not an archive."""
    name = Path(path).name.lower()
    return next((s for s in ARCHIVE_SUFFIXES if name.endswith(s) and len(name) > len(s)), None)


def is_archive(path: Path) -> bool:
    return archive_suffix(path) is not None


def archive_stem(path: Path) -> str:
    """The archive's file name without its archive ending (``chair.tar.gz`` -> ``chair``)."""
    suffix = archive_suffix(path)
    if suffix is None:
        raise ValueError(f"{path}: not an archive name ({', '.join(ARCHIVE_SUFFIXES)})")
    return Path(path).name[: -len(suffix)]


def path_problem(name: str) -> str | None:
    """Why the member path ``name`` would leave the extraction folder (``None``: it stays)."""
    if not name or "\x00" in name:
        return "empty or NUL-containing member name"
    posix = name.replace("\\", "/")
    windows = PureWindowsPath(name)
    if posix.startswith("/") or windows.drive or windows.root:
        return "absolute path: it would be written outside the extraction folder"
    if ".." in posix.split("/"):
        return "path with '..': it would be written outside the extraction folder"
    return None


def normalized(name: str) -> str:
    """``name`` as a relative POSIX path without empty or ``.`` components."""
    return "/".join(p for p in name.replace("\\", "/").split("/") if p not in ("", "."))


def link_target(link_name: str, target: str, relative_to_link: bool) -> str | None:
    """The member name a link resolves to, or ``None`` when it leaves the folder.

    Symbolic links resolve against the link's folder; hard links (``relative_to_link``
    False) name an archive path directly.
    """
    if not target or target.startswith("/") or PureWindowsPath(target).drive:
        return None
    base = posixpath.dirname(link_name) if relative_to_link else ""
    joined = posixpath.normpath(posixpath.join(base, target.replace("\\", "/")))
    if joined == ".." or joined.startswith("../") or joined == ".":
        return None
    return joined


# ----------------------------------------------------------------------------- listing
def _fail(archive: Path, member: str, problem: str) -> ArchiveError:
    return ArchiveError(f"{archive}: member {member!r}: {problem}")


def _zip_members(archive: Path, zf: zipfile.ZipFile) -> Iterator[Member]:
    for info in zf.infolist():
        problem = path_problem(info.filename)
        if problem:
            raise _fail(archive, info.filename, problem)
        name = normalized(info.filename)
        mode = info.external_attr >> 16
        if stat.S_ISLNK(mode):
            if info.file_size > MAX_LINK_BYTES:
                raise _fail(archive, info.filename, f"symlink of {info.file_size} bytes (at most {MAX_LINK_BYTES})")
            raw = zf.read(info).decode("utf-8", "replace")
            target = link_target(name, raw, relative_to_link=True)
            if target is None:
                raise _fail(archive, info.filename, f"symlink to {raw!r} points outside the archive folder")
            yield Member(name, "link", target=target)
        elif info.is_dir():
            yield Member(name, "dir")
        elif stat.S_IFMT(mode) not in (0, stat.S_IFREG, stat.S_IFDIR):  # 0: permission bits only
            raise _fail(archive, info.filename, "special file (not a regular file or folder)")
        else:
            yield Member(name, "file", size=info.file_size)


def _tar_members(archive: Path, tf: tarfile.TarFile) -> Iterator[Member]:
    for info in tf:  # header by header: the next header is read only when this one is checked
        problem = path_problem(info.name)
        if problem:
            raise _fail(archive, info.name, problem)
        name = normalized(info.name)
        if info.issym() or info.islnk():
            target = link_target(name, info.linkname, relative_to_link=info.issym())
            if target is None:
                kind = "symlink" if info.issym() else "hard link"
                raise _fail(archive, info.name, f"{kind} to {info.linkname!r} points outside the archive folder")
            yield Member(name, "link", target=target)
        elif info.isdir():
            yield Member(name, "dir")
        elif info.isfile():
            yield Member(name, "file", size=info.size)
        else:
            raise _fail(archive, info.name, "special file (device, FIFO or other; not a regular file or folder)")


def _limited(
    archive: Path, members: Iterable[Member], max_members: int, max_bytes: int, max_ratio: float
) -> list[Member]:
    """``members`` as a list, refused at the first member that crosses a limit (no later
    member is read). The ratio is declared content bytes over the archive's bytes on disk."""
    on_disk = max(archive.stat().st_size, 1)
    listed: list[Member] = []
    total = 0
    for member in members:
        listed.append(member)
        total += member.size
        if len(listed) > max_members:
            raise ArchiveError(f"{archive}: at least {len(listed)} members, more than the limit of {max_members}")
        if total > max_bytes:
            raise ArchiveError(f"{archive}: at least {total} bytes of content, more than the limit of {max_bytes}")
        if total > max(RATIO_FREE_BYTES, max_ratio * on_disk):
            raise ArchiveError(
                f"{archive}: compression ratio {total / on_disk:.1f}, more than the limit of {max_ratio:g} "
                f"(a decompression bomb?): the members up to {member.name!r} declare {total} bytes of content "
                f"in {on_disk} bytes on disk"
            )
    return listed


# ----------------------------------------------------------------------------- writing
def _copy_limited(source: IO[bytes], dest: Path, budget: int, archive: Path, member: str) -> int:
    """Copy ``source`` into the new file ``dest``; returns bytes written (at most ``budget``)."""
    written = 0
    with open(dest, "xb") as out:
        for block in iter(lambda: source.read(1 << 20), b""):
            written += len(block)
            if written > budget:
                raise _fail(archive, member, "content larger than declared (extraction limit reached)")
            out.write(block)
    return written


def _write_members(
    archive: Path, members: list[Member], dest: Path, open_member: Callable[[str], IO[bytes]], max_bytes: int
) -> None:
    kinds = {m.name: m.kind for m in members}
    budget = max_bytes
    for member in members:
        if not member.name:
            continue
        path = dest.joinpath(*member.name.split("/"))
        if member.kind == "dir":
            path.mkdir(parents=True, exist_ok=True)
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        if member.kind == "file":
            if path.is_file():  # a repeated member: the later one wins, as with tar
                path.unlink()
            with open_member(member.name) as source:
                budget -= _copy_limited(source, path, budget, archive, member.name)
    for member in members:  # links last: copies of the regular files they name
        if member.kind != "link":
            continue
        if kinds.get(member.target or "") != "file":
            raise _fail(archive, member.name, f"link to {member.target!r}, which is not a regular file in the archive")
        path = dest.joinpath(*member.name.split("/"))
        path.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(dest.joinpath(*member.target.split("/")), path)


def list_members(
    archive: Path, max_members: int = MAX_MEMBERS, max_bytes: int = MAX_BYTES, max_ratio: float = MAX_RATIO
) -> list[Member]:
    """Every member of ``archive``, checked (raises :class:`ArchiveError` on the first unsafe
    member, the first member crossing a limit, or an unreadable archive)."""
    archive = Path(archive)
    suffix = archive_suffix(archive)
    if suffix is None:
        raise ArchiveError(f"{archive}: not an archive ({', '.join(ARCHIVE_SUFFIXES)})")
    if not archive.is_file():
        raise ArchiveError(f"{archive}: no such file")
    try:
        if suffix == ".zip":
            with zipfile.ZipFile(archive) as zf:
                return _limited(archive, _zip_members(archive, zf), max_members, max_bytes, max_ratio)
        with tarfile.open(archive, "r:*") as tf:
            return _limited(archive, _tar_members(archive, tf), max_members, max_bytes, max_ratio)
    except ArchiveError:
        raise
    except (zipfile.BadZipFile, tarfile.TarError, EOFError, OSError, ValueError) as exc:
        raise ArchiveError(f"{archive}: unreadable {suffix} archive ({type(exc).__name__}: {exc})") from None


def extract_archive(
    archive: Path,
    dest: Path,
    max_members: int = MAX_MEMBERS,
    max_bytes: int = MAX_BYTES,
    max_ratio: float = MAX_RATIO,
) -> list[Member]:
    """Extract ``archive`` into the existing folder ``dest`` after checking every member (see
    the module docstring); returns the members. Nothing is written when a check fails."""
    archive, dest = Path(archive), Path(dest)
    members = list_members(archive, max_members, max_bytes, max_ratio)
    order = sorted(members, key=lambda m: (m.kind != "dir", m.name))
    try:
        if archive_suffix(archive) == ".zip":
            with zipfile.ZipFile(archive) as zf:
                names = {normalized(i.filename): i for i in zf.infolist()}
                _write_members(archive, order, dest, lambda n: zf.open(names[n]), max_bytes)
        else:
            with tarfile.open(archive, "r:*") as tf:
                infos = {normalized(i.name): i for i in tf.getmembers()}
                _write_members(archive, order, dest, lambda n: tf.extractfile(infos[n]), max_bytes)
    except ArchiveError:
        raise
    except (zipfile.BadZipFile, tarfile.TarError, EOFError, OSError) as exc:
        raise ArchiveError(f"{archive}: extraction failed ({type(exc).__name__}: {exc})") from None
    return members


@contextmanager
def extracted(
    archive: Path, max_members: int = MAX_MEMBERS, max_bytes: int = MAX_BYTES, max_ratio: float = MAX_RATIO
) -> Iterator[Path]:
    """A temporary folder holding the safely extracted ``archive``; removed on exit."""
    with tempfile.TemporaryDirectory(prefix="assemlm-archive-") as tmp:
        extract_archive(archive, Path(tmp), max_members, max_bytes, max_ratio)
        yield Path(tmp)
