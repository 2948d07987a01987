"""Safe output locations: checked before work starts, published atomically, never
clobbering a user's files.

Every directory the project writes (a run, a ``compare`` report) is assembled in a
hidden sibling, ``.<name>.tmp-<pid>-<random>``, and renamed into place only when it is
complete. The rules, applied by :func:`check_output_dir` before any work starts and
again at publication:

* a missing directory is created (its parents too);
* an empty directory is filled;
* a directory that holds an earlier output of the same kind and nothing else is
  replaced only when the caller asks for it (``force=True``, ``--force``);
* anything else (a file, a directory holding other files, a path under a file, an
  unwritable location, an over-long name) is refused with an :class:`OutputError`
  that names the path; nothing is deleted, moved or overwritten.

A run killed while it publishes (SIGKILL, power loss) can leave a hidden temporary or
the previous output moved aside; the next write to the same place removes such
leftovers of dead processes and, if the previous output was moved aside and never
replaced, puts it back.

JSON files are strict (RFC 8259): non-finite numbers are written as ``null``
(:func:`dumps_json`).
"""

from __future__ import annotations

import errno
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from atlas_mpc.errors import OutputError

#: Characters the staging names add to an output directory's name.
_STAGING_OVERHEAD = 40
_STALE = re.compile(r"^\.(?P<name>.+)\.(?P<kind>tmp|old)-(?P<pid>\d+)(?:-.*)?$")

#: Decides whether an existing, non-empty directory is an earlier output of this kind.
IsPrevious = Callable[[Path], bool]


def _name_max(existing: Path) -> int:
    try:
        return int(os.pathconf(existing, "PC_NAME_MAX"))
    except (OSError, ValueError):
        return 255


def _nearest_existing(p: Path) -> Path:
    a = p
    while not os.path.lexists(a):
        if a.parent == a:
            break
        a = a.parent
    return a


def describe_contents(d: Path, limit: int = 4) -> str:
    """A few entries of directory ``d``, for error messages."""
    try:
        names = sorted(os.listdir(d))
    except OSError:
        return "unreadable contents"
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def holds_only(d: Path, marker: str, allowed: set[str] | frozenset[str]) -> bool:
    """``d`` contains ``marker`` and no entry outside ``allowed`` (an earlier output of a
    kind whose files are known)."""
    try:
        names = set(os.listdir(d))
    except OSError:
        return False
    return marker in names and names <= set(allowed)


def check_output_dir(
    path: str | os.PathLike[str] | None,
    *,
    force: bool = False,
    is_previous: IsPrevious,
    kind: str = "run",
) -> Path:
    """Validate an output directory before any work is done; returns it as a Path.

    Parameters
    ----------
    path
        The directory the caller wants to write.
    force
        Replace an earlier output of the same kind found there.
    is_previous
        Whether a non-empty existing directory is an earlier output of this kind
        (and holds nothing else).
    kind
        What is written (``"run"``, ``"comparison"``), for messages.

    Raises
    ------
    OutputError
        Naming the path and what is wrong with it.
    """
    if path is None or not str(path).strip():
        raise OutputError("the output directory name is empty", path="")
    p = Path(os.path.expanduser(str(path)))
    if "\0" in str(p):
        raise OutputError("the output directory name contains a NUL byte", path=repr(str(p)))
    existing = _nearest_existing(p.absolute())
    limit = _name_max(existing if existing.is_dir() else existing.parent)
    for part in p.absolute().parts:
        if len(os.fsencode(part)) > limit - _STAGING_OVERHEAD:
            raise OutputError(
                f"a path component is {len(os.fsencode(part))} bytes long; at most "
                f"{limit - _STAGING_OVERHEAD} are allowed here",
                path=str(p),
            )
    if len(os.fsencode(str(p.absolute()))) > 4000:
        raise OutputError("the path is too long", path=str(p))
    if os.path.lexists(p):
        if p.is_symlink() and not p.exists():
            raise OutputError("is a dangling symbolic link; choose another directory", path=str(p))
        if p.is_symlink():  # written into the link's directory: the link stays a link
            p = p.resolve()
        if p.is_dir():
            _refuse_unreplaceable(p)
        if not p.is_dir():
            raise OutputError(
                "exists and is not a directory; it is left untouched (choose another --out)",
                path=str(p),
            )
        try:
            empty = not any(os.scandir(p))
        except OSError as exc:
            raise OutputError(f"cannot read the directory: {exc.strerror}", path=str(p)) from None
        if not empty:
            if not is_previous(p):
                raise OutputError(
                    f"is not empty and does not hold an earlier {kind} only (it holds "
                    f"{describe_contents(p)}); nothing is written there: choose another "
                    "directory",
                    path=str(p),
                )
            if not force:
                raise OutputError(
                    f"holds an earlier {kind}; pass --force to replace it, or choose "
                    "another directory",
                    path=str(p),
                )
        parent = p.parent
    else:
        parent = existing
    if not parent.is_dir():
        raise OutputError(f"cannot create it: {parent} is not a directory", path=str(p))
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot create it: {parent} is not writable", path=str(p))
    return p


def _refuse_unreplaceable(p: Path) -> None:
    """An output directory is published by renaming onto it: refuse, before any work, a
    mount point (the rename fails) and the current directory or one above it (renaming
    it away would pull the directory out from under the shell)."""
    if os.path.ismount(p):
        raise OutputError("is a mount point; choose a directory inside it", path=str(p))
    here = Path.cwd().resolve()
    target = p.resolve()
    if target == here or target in here.parents:
        raise OutputError(
            "is the current directory or holds it; choose a new directory (e.g. ./out)",
            path=str(p),
        )


def clean_stale(parent: Path, name: str) -> None:
    """Remove the staging leftovers of dead processes for output ``parent/name``; put
    back an earlier output that a killed publication had moved aside."""
    try:
        entries = os.listdir(parent)
    except OSError:
        return
    for entry in entries:
        m = _STALE.match(entry)
        if not m or m["name"] != name or _pid_alive(int(m["pid"])):
            continue
        leftover = parent / entry
        if m["kind"] == "old" and not os.path.lexists(parent / name):
            try:
                os.replace(leftover, parent / name)
                continue
            except OSError:
                pass
        if m["kind"] == "tmp":
            shutil.rmtree(leftover, ignore_errors=True)


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def staged_dir(
    dest: str | os.PathLike[str], *, force: bool, is_previous: IsPrevious, kind: str = "run"
) -> Iterator[Path]:
    """Yield a fresh hidden directory beside ``dest``; publish it as ``dest`` on exit.

    On any exception (interruption included) the staging directory is removed and
    ``dest`` is left exactly as it was.
    """
    dest = check_output_dir(dest, force=force, is_previous=is_previous, kind=kind)
    parent = dest.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create {parent}: {exc.strerror}", path=str(dest)) from None
    clean_stale(parent, dest.name)
    try:
        tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{dest.name}.tmp-{os.getpid()}-"))
    except OSError as exc:
        raise OutputError(f"cannot write in {parent}: {exc.strerror}", path=str(dest)) from None
    try:
        try:
            yield tmp
            _publish(tmp, dest, force=force, is_previous=is_previous, kind=kind)
        except OSError as exc:
            raise OutputError(f"writing failed: {exc.strerror or exc}", path=str(dest)) from None
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _publish(tmp: Path, dest: Path, *, force: bool, is_previous: IsPrevious, kind: str) -> None:
    _chmod_tree(tmp)
    check_output_dir(dest, force=force, is_previous=is_previous, kind=kind)  # re-check
    if dest.is_dir() and any(os.scandir(dest)):
        old = dest.with_name(f".{dest.name}.old-{os.getpid()}")
        os.replace(dest, old)
        try:
            os.replace(tmp, dest)
        except BaseException:
            os.replace(old, dest)
            raise
        shutil.rmtree(old, ignore_errors=True)
        return
    try:
        os.replace(tmp, dest)  # onto a missing or empty directory
    except OSError as exc:
        if exc.errno in (errno.ENOTEMPTY, errno.EEXIST):
            raise OutputError(
                "was filled by another program while this one ran; nothing is replaced",
                path=str(dest),
            ) from None
        raise


def _chmod_tree(root: Path) -> None:
    """Ordinary permissions (mkdtemp makes private directories)."""
    root.chmod(0o755)
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            os.chmod(os.path.join(dirpath, d), 0o755)
        for f in filenames:
            os.chmod(os.path.join(dirpath, f), 0o644)


# ---------------------------------------------------------------------------
# Strict JSON
# ---------------------------------------------------------------------------


def jsonable(o: Any) -> Any:
    """``o`` as plain JSON data: NumPy values unpacked, non-finite floats as None."""
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return jsonable(o.tolist())
    if isinstance(o, np.generic):
        return jsonable(o.item())
    if isinstance(o, bool) or o is None or isinstance(o, int | str):
        return o
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    return str(o)


def dumps_json(o: Any) -> str:
    """Strict JSON text (``NaN``/``Infinity`` written as ``null``), indented, newline."""
    return json.dumps(jsonable(o), indent=2, allow_nan=False) + "\n"
