"""Atomic file writes: a reader (or a crash) never sees half a file.

Everything the tool writes for users (JSON results, checkpoints, datasets,
figures) goes through these: the data is written to a temporary file in the
target's folder, then renamed over the target in one step.

What is already at the target decides how (a rename over ``/dev/null`` would,
as root, replace the device itself with a plain file):

- nothing, or a regular file: the rename above. A symlink is written through:
  the file it points to is replaced and the link stays a link; a file that
  is replaced keeps its permissions.
- a FIFO or a character device (``/dev/null``, ``/dev/stdout``, a terminal):
  the content is written into it once it is complete; nothing is renamed or
  removed there.
- a directory, a block device or a socket: :class:`OutputPathError`, before
  anything is written.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import shutil
import stat
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator


class OutputPathError(OSError):
    """An output path names something a file cannot be written over or into."""


def _destination(path: Path) -> tuple[Path, os.stat_result | None, bool]:
    """(the file the content goes to, its stat or None if there is none yet, whether it is
    written into rather than replaced). A symlink leads to what it points to."""
    try:
        st = os.stat(path)  # follows symlinks: the kind of what the content would land in
    except FileNotFoundError:
        # nothing there, or a link to nothing: the file is created where a plain open() would create it
        return (Path(os.path.realpath(path)) if os.path.islink(path) else path), None, False
    if stat.S_ISREG(st.st_mode):
        return Path(os.path.realpath(path)), st, False
    if stat.S_ISFIFO(st.st_mode) or stat.S_ISCHR(st.st_mode):
        return path, st, True
    what = ("a directory" if stat.S_ISDIR(st.st_mode) else "a block device" if stat.S_ISBLK(st.st_mode)
            else "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
    hint = f"; give a file name inside it, e.g. {path / 'out.json'}" if stat.S_ISDIR(st.st_mode) else ""
    raise OutputPathError(f"cannot write {path}: it is {what}{hint}")


def writable_problem(path: Path, *, folder: bool = False) -> str | None:
    """Why a file (or with ``folder`` a folder that files go into) cannot be written at ``path``,
    or None: asked before the work that produces it, so that a path that would fail at the end is
    refused at the start. By the rules above: a regular file (or a link to one) is replaced by
    one written beside it, so its folder must take a new file; a FIFO or character device must
    be writable; a missing path's nearest existing ancestor must be a folder that takes the
    folders still missing. Tried, not guessed from permission bits (root passes those): the file
    or the first missing folder is made there and removed at once, so nothing stays."""
    try:
        st = os.stat(path)  # follows symlinks, as the writers do
    except FileNotFoundError:
        st = None
    except NotADirectoryError:  # a file on the way
        ancestor = Path(path).parent
        while ancestor != ancestor.parent and not os.path.isfile(ancestor):
            ancestor = ancestor.parent
        return f"{ancestor} is a file, not a folder"
    except OSError as exc:  # a loop of links, no permission to look
        return exc.strerror or str(exc)
    if st is None:
        target = Path(os.path.realpath(path))  # a link to nothing: its target is created
        first_missing = target if folder else target.parent
        while not os.path.lexists(first_missing.parent) and first_missing.parent != first_missing:
            first_missing = first_missing.parent
        if not os.path.isdir(first_missing.parent):
            return f"{first_missing.parent} is a file, not a folder"
        if os.path.lexists(first_missing):  # the file's folder is there: it must take a new file
            return _takes_file(first_missing)
        return _makes(first_missing)
    kind = stat.S_IFMT(st.st_mode)
    if folder:
        return _takes_file(Path(path)) if kind == stat.S_IFDIR else "it is a file; a folder is needed there"
    if kind == stat.S_IFDIR:
        return f"it is a directory; give a file name inside it, e.g. {Path(path) / 'out.json'}"
    if kind in (stat.S_IFIFO, stat.S_IFCHR):
        return None if os.access(path, os.W_OK) else "permission denied"
    if kind != stat.S_IFREG:
        return "it is " + ("a block device" if kind == stat.S_IFBLK else "a socket" if kind == stat.S_IFSOCK
                           else "not a regular file")
    return _takes_file(Path(os.path.realpath(path)).parent)


def _takes_file(where: Path) -> str | None:
    """Why the folder ``where`` takes no new file, or None: one is made there and removed at once."""
    try:
        fd, name = tempfile.mkstemp(prefix=".uamp-check-", dir=where)
    except OSError as exc:
        return f"{where} takes no new file ({exc.strerror or exc})"
    os.close(fd)
    os.unlink(name)
    return None


def _makes(folder: Path) -> str | None:
    """Why the missing ``folder`` cannot be made (the first of those a write would make), or None:
    it is made and removed at once."""
    try:
        os.mkdir(folder)
    except OSError as exc:
        return f"{folder} cannot be made ({exc.strerror or exc})"
    with contextlib.suppress(OSError):  # someone else's file in it since: theirs now
        os.rmdir(folder)
    return None


@contextlib.contextmanager
def names_path(path: Path, hint: str = "") -> Iterator[None]:
    """An OSError in the block is raised again naming ``path`` (and ``hint`` after the system's
    reason): a write that fails names the temporary file it was writing, or no file at all (a
    full disk), and the user should read the file they asked for (:func:`uamp.cli.common.os_error_line`)."""
    try:
        yield
    except OSError as exc:
        if exc.strerror is None or (exc.filename == str(path) and exc.filename2 is None and not hint):
            raise  # a sentence of its own (OutputPathError), or it names the path already
        raise OSError(exc.errno, exc.strerror + hint, str(path)) from exc  # the errno's subclass


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """:func:`_atomic_path`, whose errors name ``path`` (:func:`names_path`)."""
    with names_path(path), _atomic_path(Path(path)) as tmp:
        yield tmp


@contextlib.contextmanager
def _atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path to write to (with ``path``'s suffix); when the block succeeds its
    content goes to ``path`` (renamed over a regular file, written into a FIFO or a character
    device: see the module's docstring), and it is removed either way. A directory, block
    device or socket at ``path`` raises :class:`OutputPathError` before the block runs."""
    path = Path(path)
    target, existing, into = _destination(path)
    if into:  # spooled in the temp folder: the device's folder (/dev) is not ours to write in
        fd, tmp = tempfile.mkstemp(prefix=f".uamp-{path.name}.", suffix=path.suffix)
    else:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=target.suffix, dir=target.parent)
    os.close(fd)
    try:
        if existing is not None and not into:
            mode = stat.S_IMODE(existing.st_mode)  # the file being replaced keeps its permissions
        else:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask  # mkstemp makes 0600; give the file the permissions open() would
        os.chmod(tmp, mode)
        yield Path(tmp)
        if into:
            with open(tmp, "rb") as src, open(path, "wb") as dst:
                shutil.copyfileobj(src, dst)
        else:
            os.replace(tmp, target)
    finally:
        Path(tmp).unlink(missing_ok=True)


def write_atomic(path: Path, writer: Callable[[Path], Any]) -> Path:
    """``writer(tmp_path)`` writes the content; the result appears at ``path`` atomically."""
    with atomic_path(path) as tmp:
        writer(tmp)
    return Path(path)


def jsonable(value: Any) -> Any:
    """Plain JSON values: non-finite floats become null / "inf", numpy scalars plain numbers."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        try:
            value = value.item()
        except (TypeError, ValueError):
            pass
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


def write_json(path: Path, data: Any) -> Path:
    """JSON (indented, non-finite numbers made explicit) written atomically."""
    text = json.dumps(jsonable(data), indent=2) + "\n"
    return write_atomic(path, lambda tmp: tmp.write_text(text))


def plain(value: Any) -> Any:
    """Plain dicts, lists and numbers only (tuples and arrays become lists, non-finite
    floats strings), so that ``torch.load(weights_only=True)`` accepts the payload."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return plain(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def write_torch_payload(path: Path, payload: dict[str, Any]) -> Path:
    """``torch.save(payload)`` to ``path`` atomically; the file at ``path`` before stays intact
    until the new one is complete. Serialised in memory first: torch's writer turns a full disk
    into ``RuntimeError: unexpected pos ...`` (to a file object too, raised over the OSError), while
    writing the bytes raises the OSError (ENOSPC) that says what happened."""
    import torch  # heavy: JSON and CSV writers of this module never need it

    buffer = io.BytesIO()
    torch.save(payload, buffer)
    data = buffer.getvalue()
    return write_atomic(path, lambda tmp: tmp.write_bytes(data))


def read_torch_payload(path: Path, *, file_format: str, version: int, what: str,
                       error: type[Exception]) -> dict[str, Any]:
    """Load a dict saved with ``torch.save`` that carries ``format`` and ``version``
    headers, with ``weights_only=True`` (no code runs on load). A missing, truncated,
    foreign or other-version file raises ``error`` with a message saying which."""
    import torch  # heavy: JSON and CSV writers of this module never need it

    path = Path(path)
    if not path.is_file():
        raise error(f"{what} {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated, corrupted, or a pickle with code in it
        first = str(exc).splitlines()[0][:200] if str(exc) else ""
        raise error(f"cannot read {what} {path}: it is corrupted or not a uamp {what} "
                    f"({type(exc).__name__}: {first})") from None
    if not isinstance(payload, dict) or payload.get("format") != file_format:
        raise error(f"{path} is not a uamp {what} (no '{file_format}' header)")
    if payload.get("version") != version:
        raise error(f"{what} {path} has format version {payload.get('version')}, this uamp reads version {version}")
    return payload
