"""Output folders of the commands (`wmm run`, `wmm analyze`, `wmm demo` ``--out DIR``): checked before anything
runs, and written without ever following a symlink.

- :func:`check_out_dir` before the run: DIR (or, when it does not exist yet, its nearest existing ancestor)
  must be a folder this process can create files in — probed by creating one, so a read-only file system counts
  as well as permissions —, and the files and subfolders the command writes must not be folders / files
  already;
- :func:`write_file` writes a file as a temporary file in its folder, then ``os.replace``: a symlink at that
  name is replaced by the regular file (never written through), and an interrupted write leaves the old file;
- :func:`staged` gives a fresh folder to write a whole result into (code that writes plain paths), and moves
  every file of it into DIR the same way once it is complete.

Every failure is an :class:`OutputError` (one line, exit 2 at the CLI).
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

from wmm_control.errors import WmmError

__all__ = ["OutputError", "check_out_dir", "make_dir", "write_file", "staged"]


class OutputError(WmmError, OSError):
    """An output folder or file cannot be written: the message says which and why."""


def _nearest_existing(path: Path) -> Path:
    """``path`` itself when it exists (or is a symlink, even a broken one), else its nearest such ancestor."""
    while not (path.exists() or path.is_symlink()) and path != path.parent:
        path = path.parent
    return path


def _kind(path: Path) -> str:
    if path.is_symlink():
        return "a broken symlink" if not path.exists() else "a symlink"
    return "a folder" if path.is_dir() else "a file"


def check_out_dir(path: str | Path, *, files: tuple[str, ...] = (), dirs: tuple[str, ...] = (),
                  option: str = "--out") -> Path:
    """``path`` as a Path once it is usable as the output folder of a command that writes ``files`` and the
    subfolders ``dirs`` in it; OutputError (naming ``option``) when it exists and is not a folder, when one of
    ``files`` is a folder, one of ``dirs`` is not a real folder (a file, a symlink), or nothing can be created
    there. Creates nothing."""
    out = Path(path)
    where = f"{option} {out}"
    if (out.exists() and not out.is_dir()) or (out.is_symlink() and not out.exists()):
        raise OutputError(f"{where}: expected a folder (or a path to create one at), found {_kind(out)}")
    if out.is_dir():
        for name in files:
            p = out / name
            if p.is_dir() and not p.is_symlink():
                raise OutputError(f"{where}: {name} is a folder, expected a file name free to write")
        for name in dirs:
            p = out / name
            if p.is_symlink() or (p.exists() and not p.is_dir()):
                raise OutputError(f"{where}: {name} is {_kind(p)}, expected a folder (or nothing)")
        probe = out
    else:
        probe = _nearest_existing(out)
        if not probe.is_dir():
            raise OutputError(f"{where}: {probe} is {_kind(probe)}, so no folder can be created there")
    try:
        fd, name = tempfile.mkstemp(prefix=".wmm-probe-", dir=probe)
        os.close(fd)
        os.unlink(name)
    except OSError as err:
        raise OutputError(f"{where}: cannot create files in {probe} ({err.strerror or err})") from err
    return out


def make_dir(path: str | Path) -> Path:
    """``path`` and its parents as folders (OutputError when that fails)."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"{path}: cannot create the folder ({err.strerror or err})") from err
    return path


def write_file(path: str | Path, content: str | bytes | Callable[[BinaryIO], None]) -> None:
    """Write ``path`` (text as UTF-8, bytes, or what ``content(file)`` writes) through a temporary file in its
    folder and ``os.replace``: whatever was at ``path`` (a file, a symlink) is replaced, never written through.
    The file gets the usual mode (0o666 less the umask)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o666)
        try:
            with os.fdopen(fd, "wb") as f:
                if callable(content):
                    content(f)
                else:
                    f.write(content.encode() if isinstance(content, str) else content)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    except OSError as err:
        raise OutputError(f"{path}: cannot write ({err.strerror or err})") from err


@contextlib.contextmanager
def staged(out: str | Path) -> Iterator[Path]:
    """A fresh temporary folder (in ``out``, or in its nearest existing ancestor when ``out`` does not exist
    yet) to write a result into; when the block completes, every file in it is moved into ``out`` (created as
    needed) with ``os.replace``, replacing what is there without following a symlink. On an error the folder is
    removed and ``out`` is left as it was (not created)."""
    out = Path(out)
    base = out if out.is_dir() else _nearest_existing(out)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=".wmm-out-", dir=base))
    except OSError as err:
        raise OutputError(f"{out}: cannot create a folder in {base} ({err.strerror or err})") from err
    try:
        yield tmp
        make_dir(out)
        for src in sorted(tmp.rglob("*")):
            if src.is_dir():
                continue
            dest = out / src.relative_to(tmp)
            if dest.parent != out:
                make_dir(dest.parent)
            try:
                os.replace(src, dest)
            except OSError as err:
                raise OutputError(f"{dest}: cannot write ({err.strerror or err})") from err
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
