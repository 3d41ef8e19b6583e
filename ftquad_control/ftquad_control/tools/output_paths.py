"""Output locations: folders and files that the tools write, with errors that name the path and why.

The command-line tools check their outputs *before* the work that produces them (a sweep or a
long run is not thrown away for a typo in ``--json``) and write them with the same errors. Each
error is an :class:`OutputError`, an ``OSError`` whose message is one line: what, the path, the
reason, e.g. ``cannot write the metrics file runs/x/m.json: runs/x is a file, not a folder``.
The checks leave nothing behind (folders they had to create to test are removed again).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["OutputError", "check_folder", "check_file", "make_folder", "write_text"]


class OutputError(OSError):
    """An output folder or file that cannot be created or written; the message says which and why."""


def _blocker(path: Path) -> Path | None:
    """The first existing ancestor of ``path`` (or ``path`` itself) that is not a folder, if any."""
    for candidate in (path, *path.parents):
        if candidate.exists():
            return None if candidate.is_dir() else candidate
    return None


def _reason(folder: Path, exc: OSError | None, target: Path) -> str:
    """Why ``target`` (``folder`` or a file in it) cannot be written: a file in the way, else ``exc``."""
    blocker = _blocker(folder)
    if blocker is not None:
        return "it is a file, not a folder" if blocker == target else f"{blocker} is a file, not a folder"
    if exc is None:
        return "unknown reason"
    return exc.strerror or str(exc)


def _probe_folder(folder: Path, name: str | None = None) -> None:
    """Create the missing part of ``folder`` and a file in it (``name``, or a scratch name), then
    remove them again."""
    missing = []
    for candidate in (folder, *folder.parents):
        if candidate.exists():
            break
        missing.append(candidate)
    created = []
    try:
        for candidate in reversed(missing):
            candidate.mkdir()
            created.append(candidate)
        if name is None:
            fd, scratch = tempfile.mkstemp(dir=folder, prefix=".ftquad_probe_")
            os.close(fd)
        else:
            scratch = folder / name
            open(scratch, "x").close()  # noqa: SIM115 - removed at once
        os.unlink(scratch)
    finally:
        for candidate in reversed(created):
            try:
                candidate.rmdir()
            except OSError:
                pass


def check_folder(path: str | os.PathLike, what: str = "output folder") -> Path:
    """Raise OutputError unless ``path`` is (or can be created as) a folder that files can be written to."""
    p = Path(path)
    if _blocker(p) is not None:
        raise OutputError(f"cannot create the {what} {p}: {_reason(p, None, p)}")
    try:
        _probe_folder(p)
    except OSError as exc:
        raise OutputError(f"cannot create the {what} {p}: {_reason(p, exc, p)}") from None
    return p


def check_file(path: str | os.PathLike, what: str = "output file") -> Path:
    """Raise OutputError unless the file ``path`` can be written (its folder created if needed).
    An existing file is not changed."""
    p = Path(path)
    if p.is_dir():
        raise OutputError(f"cannot write the {what} {p}: it is a folder")
    blocker = _blocker(p.parent)
    if blocker is not None:
        raise OutputError(f"cannot write the {what} {p}: {blocker} is a file, not a folder")
    try:
        if p.exists():
            with open(p, "ab"):
                pass
        else:
            _probe_folder(p.parent, p.name)
    except OSError as exc:
        raise OutputError(f"cannot write the {what} {p}: {_reason(p.parent, exc, p)}") from None
    return p


def make_folder(path: str | os.PathLike, what: str = "output folder") -> Path:
    """``mkdir -p path``; OutputError names the path and the reason."""
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the {what} {p}: {_reason(p, exc, p)}") from None
    return p


def write_text(path: str | os.PathLike, text: str, what: str = "output file") -> Path:
    """Write ``text`` to ``path`` (its folder created if needed); OutputError names the path and the reason."""
    p = Path(path)
    if p.is_dir():
        raise OutputError(f"cannot write the {what} {p}: it is a folder")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    except OSError as exc:
        raise OutputError(f"cannot write the {what} {p}: {_reason(p.parent, exc, p)}") from None
    return p
