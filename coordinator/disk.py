"""Files on a disk that may be full: the disk in words a user can act on, a file written whole or not at all, and
somewhere else it fits.

A run's small files (``summary.json``, ``recorder.json``) must survive the disk its recording filled: each is
written to a temporary file beside its place and renamed over it (a reader sees the old file or the whole new
one, never a 0-byte one); if the disk refuses, it goes to the first of `fallback_places` that takes it, and the
one line on stderr says where. Whoever reads it back looks in the same places, in the same order (`find`).
"""

from __future__ import annotations

import contextlib
import errno
import os
import sys
import tempfile
from collections.abc import Iterable
from pathlib import Path

from gridswarm.errors import GridswarmError

__all__ = ["DiskError", "describe_room", "disk_of", "fallback_places", "find", "free_bytes", "places_with_room",
           "write_or_fallback", "write_whole"]


class DiskError(GridswarmError):
    """A file system refused to write a file; the message names the file, the error and the disk."""

    def __init__(self, path: str | Path, exc: OSError) -> None:
        self.path = Path(path)
        self.errno_name = errno.errorcode.get(exc.errno or 0, "EIO")
        super().__init__(f"cannot write {path} ({self.errno_name}: {exc.strerror or exc}) on {disk_of(path)}")


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}".replace(".0 ", " ")
        n /= 1024
    raise AssertionError  # pragma: no cover


def _existing(path: Path) -> Path:
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _mount_point(path: Path) -> Path:
    path = _existing(path)
    while not os.path.ismount(path):
        path = path.parent
    return path


def _fs_type(mount: Path) -> str:
    """The file system type of a mount point, from /proc/mounts (the last mount there wins); "" if unknown."""
    found = ""
    with contextlib.suppress(OSError):
        for line in Path("/proc/mounts").read_text().splitlines():
            parts = line.split()
            if len(parts) > 2 and parts[1].replace("\\040", " ") == str(mount):
                found = parts[2]
    return found


def free_bytes(path: str | Path) -> int:
    """Bytes an unprivileged writer may still use on the disk holding ``path``."""
    st = os.statvfs(_existing(Path(path)))
    return st.f_bavail * st.f_frsize


def disk_of(path: str | Path) -> str:
    """The disk holding ``path``, e.g. "the tmpfs at /mnt/small (256 KiB, 0 B free)"."""
    mount = _mount_point(Path(path))
    try:
        st = os.statvfs(_existing(Path(path)))
    except OSError:
        return f"the file system at {mount}"
    kind = _fs_type(mount) or "file system"
    return f"the {kind} at {mount} ({_size(st.f_blocks * st.f_frsize)}, {_size(st.f_bavail * st.f_frsize)} free)"


def write_whole(path: str | Path, data: bytes | str) -> None:
    """Write ``path`` whole or not at all (a temporary file beside it, renamed over it); raises `DiskError`."""
    path = Path(path)
    payload = data.encode() if isinstance(data, str) else data
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(payload)
            f.flush()
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise DiskError(path, exc) from None


def fallback_places(run_id: str, name: str) -> list[Path]:
    """Where a run's file ``name`` goes when its own folder's disk refuses it, in the order tried."""
    roots = [Path(tempfile.gettempdir()), Path("/var/tmp"), Path.home()]
    unique = list(dict.fromkeys(r.absolute() for r in roots))
    return [root / f"gridswarm-{run_id}" / name for root in unique]


def write_or_fallback(path: str | Path, data: bytes | str, run_id: str) -> Path:
    """`write_whole` to ``path``, else to the first fallback place that takes it (saying so on stderr); returns
    where the file is. Raises the first `DiskError` when no place takes it."""
    path = Path(path)
    try:
        write_whole(path, data)
        return path
    except DiskError as first:
        for place in fallback_places(run_id, path.name):
            try:
                place.parent.mkdir(parents=True, exist_ok=True)
                write_whole(place, data)
            except (OSError, DiskError):
                continue
            _say(f"{first}; wrote {place} instead")
            return place
        raise first from None


def find(path: str | Path, run_id: str) -> Path | None:
    """Where `write_or_fallback` put ``path``: the place itself if it holds a file, else the first fallback that
    does; None when there is none."""
    path = Path(path)
    for place in [path, *fallback_places(run_id, path.name)]:
        if place.is_file() and place.stat().st_size > 0:
            return place
    return None


def places_with_room(n_bytes: int, also: Iterable[Path] = ()) -> list[tuple[Path, int]]:
    """Writable folders (``also`` first, then the temporary folder, /var/tmp, home, the working folder) on disks
    with at least ``n_bytes`` free, each with its free bytes; one folder per disk."""
    out: list[tuple[Path, int]] = []
    seen: set[int] = set()
    for folder in [*also, Path(tempfile.gettempdir()), Path("/var/tmp"), Path.home(), Path.cwd()]:
        try:
            folder = folder.absolute()
            if not (folder.is_dir() and os.access(folder, os.W_OK)):
                continue
            device, free = folder.stat().st_dev, free_bytes(folder)
        except OSError:
            continue
        if device not in seen and free >= n_bytes:
            seen.add(device)
            out.append((folder, free))
    return out


def describe_room(places: list[tuple[Path, int]]) -> str:
    """``places_with_room``'s answer as words: "/tmp (3.1 GiB free), /root (12 GiB free)"."""
    return ", ".join(f"{p} ({_size(free)} free)" for p, free in places) or "no folder with that much room"


def _say(line: str) -> None:
    with contextlib.suppress(OSError):  # stderr may be a log on the very disk that is full
        print(line, file=sys.stderr, flush=True)
