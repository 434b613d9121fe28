"""The output folder of a run: where it may be, checked before any work, and locked while used.

Path policy
    ``--out DIR`` (the command line) may name any folder: the user chose it. A folder derived
    from the spec, which may come from someone else, stays inside the current folder: the
    default ``results/<name>/`` (``name`` a plain name, no separators) or ``output.dir``, a
    relative path that does not climb out with ``..``. Every file a run writes is confined to
    its output folder (:func:`piezoctl.output.confined`), whatever name it is built from.

Checks before computing
    :meth:`OutputDir.open` creates the folder (and its parents) and takes the lock, so an
    ``--out`` that names a file, lies under a file, is not writable or is on a full disk is
    reported before any stage runs.

Lock
    ``.piezoctl.lock`` in the folder, held with ``fcntl.flock`` for the whole run: a second run
    into the same folder stops at once and says which process holds it. The operating system
    releases the lock when the process ends, however it ends, so a stale lock cannot block a
    later run (the file itself stays, and holds the last holder's pid for the message).
    Platforms without ``fcntl`` run unlocked.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path, PurePath

from piezoctl.errors import OutputError

LOCK_NAME = ".piezoctl.lock"
RESULTS = Path("results")


def relative_inside_problem(path: str) -> str | None:
    """Why a spec-given folder may not be used (absolute, or climbing out of the current
    folder), or None."""
    p = PurePath(path)
    if p.is_absolute() or p.drive or str(path).startswith("~"):
        return (f"{path!r} is absolute; a spec writes only inside the current folder (give "
                f"another place on the command line with --out)")
    depth = 0
    for part in p.parts:
        depth += -1 if part == ".." else (0 if part == "." else 1)
        if depth < 0:
            return (f"{path!r} climbs out of the current folder with '..'; a spec writes only "
                    f"inside it (give another place on the command line with --out)")
    if "\x00" in str(path):
        return "contains a NUL character"
    return None


def choose(out, spec, spec_path) -> tuple[Path, str]:
    """(folder, how to name it in a message): ``--out``, else ``output.dir``, else
    ``results/<name>``; the spec-derived ones are checked by the validation pass and again
    here."""
    if out is not None:
        return Path(out), f"--out {out}"
    if spec.output.dir:
        why = relative_inside_problem(spec.output.dir)
        if why:
            raise OutputError(f"output.dir: {why}")
        return Path(spec.output.dir), f"output folder {spec.output.dir} (output.dir)"
    from piezoctl.validate import plain_name_problem

    name = spec.name or Path(spec_path).stem
    why = plain_name_problem(name, "the name")
    if why:
        raise OutputError(f"{spec_path}: {why} (default output folder results/<name>/; set "
                          f"`name` or use --out)")
    return RESULTS / name, f"output folder {RESULTS / name}"


class OutputDir:
    """An output folder, created, checked writable and locked (use as a context manager)."""

    def __init__(self, path: Path, label: str, fh=None):
        self.path = Path(path)
        self.label = label
        self._fh = fh

    @classmethod
    def open(cls, path, label: str | None = None, command: str | None = None) -> "OutputDir":
        path = Path(path)
        label = label or f"--out {path}"
        _make_folder(path, label)
        fh = _lock(path, label, command)
        return cls(path, label, fh)

    def close(self):
        if self._fh is not None:
            try:
                import fcntl

                fcntl.flock(self._fh.fileno(), fcntl.LOCK_UN)
            except (ImportError, OSError):
                pass
            self._fh.close()
            self._fh = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):  # pragma: no cover - closed explicitly in normal use
        self.close()


def _make_folder(path: Path, label: str):
    # walk up: the first existing ancestor must be a folder
    for parent in [path, *path.parents]:
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                if parent == path:
                    raise OutputError(f"{label}: {path} exists and is a file, not a folder")
                raise OutputError(f"{label}: {parent} is a file, so {path} cannot be a folder")
            break
    try:
        path.mkdir(parents=True, exist_ok=True)
    except PermissionError:
        raise OutputError(f"{label}: cannot create {path}: permission denied") from None
    except OSError as exc:
        raise OutputError(f"{label}: cannot create {path}: {exc.strerror or exc}") from None


def _lock(path: Path, label: str, command: str | None):
    lock = path / LOCK_NAME
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
    except PermissionError:
        raise OutputError(f"{label}: cannot write into {path}: permission denied") from None
    except OSError as exc:
        raise OutputError(f"{label}: cannot write into {path}: {exc.strerror or exc}") from None
    fh = os.fdopen(fd, "r+", encoding="utf-8")
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no locking
        return fh
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            holder = fh.read(500).strip() or "another process"
        except (OSError, UnicodeDecodeError):
            holder = "another process"
        fh.close()
        raise OutputError(f"{label}: {path} is in use by another piezoctl run ({holder}); wait "
                          f"for it to finish, or write elsewhere with --out") from None
    except OSError:  # e.g. a file system without locks: run unlocked
        return fh
    try:
        fh.seek(0)
        fh.truncate()
        cmd = command or " ".join(["piezoctl", *sys.argv[1:]])
        fh.write(f"pid {os.getpid()}, `{cmd[:200]}`, since "
                 f"{time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        fh.flush()
    except OSError as exc:
        fh.close()
        raise OutputError(f"{label}: cannot write into {path}: {exc.strerror or exc}") from None
    return fh
