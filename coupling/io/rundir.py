"""The run directory as a place that never loses data: what a run owns, a lock, a space reserve.

* **Ownership.** A run (and ``rainslide analyze``) writes only the files matched by
  :data:`OWN_FILES`, and notes each in the directory's manifest (:data:`MANIFEST_NAME`: one
  line per write, its path, size and modification time) as it writes it. ``--overwrite``
  removes only files the manifest holds as they were written; a directory holding any other
  file (one no run writes, or one of a run's names that this tool did not write or that was
  edited since: a hand-made ``analysis/my_figure.png``, a hand-edited ``analysis/report.md``)
  is refused, naming the first such file, so a typo in ``--out`` cannot wipe a user's work.
* **Lock.** :class:`RunDirLock` takes an exclusive ``flock`` on ``DIR/.rainslide.lock`` for the
  life of a run (and of ``analyze`` writing into it); a second process is refused with the
  holder's pid. The kernel drops the lock when its process dies, so ``kill -9`` leaves no stale
  lock.
* **Space.** :class:`SpaceReserve` allocates a small file at the start; when the disk fills, it
  is freed so that ``summary.json`` can still record ``"failed"`` with the reason.
  :func:`describe_os_error` turns an ``OSError`` into one line naming the path and the free space.
"""

from __future__ import annotations

import contextlib
import errno
import fnmatch
import logging
import os
import shutil
from pathlib import Path

log = logging.getLogger(__name__)

LOCK_NAME = ".rainslide.lock"
RESERVE_NAME = ".rainslide.reserve"
MANIFEST_NAME = ".rainslide.manifest"
RESERVE_BYTES = 1 << 16  # room for summary.json (a few KB) and the last log lines

#: Glob patterns (relative to the run directory, ``/`` separated, ``*`` within one name) of
#: every file a run or ``rainslide analyze`` writes.
_WRITTEN = (
    LOCK_NAME, RESERVE_NAME, MANIFEST_NAME,
    "summary.json", "run.log", "timeseries.csv", "triggers.csv", "particles.pvd",
    "columns.npz", "columns.xdmf", "columns.h5", "columns.scratch.npy",
    "columns.balance.scratch.npy",  # the water balance per frame (coupling.run.balance)
    "columns.psi.scratch.npy",  # the pressure head per frame (coupling.run.balance)
    "snapshots/particles_*.vtu",
    "checkpoints/step_*.npz", "checkpoints/step_*.npz.sha256",
    "analysis/*.png", "analysis/report.md", "analysis/analysis.json",
    # a run on a terrain (coupling.terrain.outputs, coupling.terrain.runout)
    "terrain.vtu", "terrain.npz", "runout/*.asc", "analysis/runout/*.asc",
    # ... and its map-frame copies, CRS and GeoTIFF maps (issue 21)
    "terrain_map.vtu", "terrain.prj", "particles_map.pvd", "snapshots_map/particles_*.vtu",
    "runout/*.prj", "runout/*.tif", "analysis/runout/*.prj", "analysis/runout/*.tif",
    # every run's and a TRIGRS project's columns.nc (coupling.run.columns_nc,
    # coupling.slope.outputs); a TRIGRS project (coupling.trigrs.run)
    "columns.nc", "maps/*.asc", "maps/*.tif", "maps/*.prj",
    "checkpoints/chunk_*.npz",  # the chunked run on dask (coupling.trigrs.chunks)
    # the runout chain (coupling.trigrs.runout): its release maps, the particle run's inputs
    # and the runout rasters in SI; the particle run itself is a nested run directory
    "released.asc", "released.prj", "release_time.asc", "release_time.prj", "runout.png",
    "runout_particles.pvd",
    "particles_input/*.asc", "particles_input/*.prj", "particles_input/scene.toml",
)


def _temporary(pattern: str) -> str:
    """The pattern of the temporaries of ``pattern`` (``coupling.io.output.atomic_path``)."""
    head, _, name = pattern.rpartition("/")
    stem, _, suffix = name.rpartition(".")
    return (head + "/" if head else "") + f"{stem}.tmp.{suffix}"


#: What a run owns: the files it writes and the temporaries of their atomic writes.
OWN_FILES = _WRITTEN + tuple(_temporary(p) for p in _WRITTEN if not p.startswith("."))
OWN_DIRS = ("snapshots", "snapshots_map", "checkpoints", "runout", "analysis/runout",
            "analysis", "maps", "particles_input")  # subfolders first


class RunDirError(ValueError):
    """The run directory cannot be used as asked (not empty, foreign files, locked, no valid
    checkpoint to resume from)."""


def _match(rel: str, pattern: str) -> bool:
    parts, pats = rel.split("/"), pattern.split("/")
    return len(parts) == len(pats) and all(
        fnmatch.fnmatchcase(a, b) for a, b in zip(parts, pats, strict=True))


def is_own(rel: str) -> bool:
    """True if the file ``rel`` (relative to the run directory, ``/`` separated) is one a run
    writes."""
    return any(_match(rel, pat) for pat in OWN_FILES)


# ------------------------------------------------------------------------------------------
# the manifest: what this tool wrote
# ------------------------------------------------------------------------------------------
#: Run directories locked by this process (innermost last): where :func:`note_written` records.
_ACTIVE: list[Path] = []
#: Files a run rewrites in place as it goes (memory-mapped scratch, the appended log): the
#: manifest holds their names only.
_MUTABLE = ("run.log", "columns.scratch.npy", "columns.balance.scratch.npy",
            "columns.psi.scratch.npy")
_INTERNAL = (LOCK_NAME, RESERVE_NAME, MANIFEST_NAME)
#: Directories locked by a chain (``RunDirLock(chain=True)``): entered again by the tools it runs.
_CHAINED: list[Path] = []


def note_written(path: Path) -> None:
    """Record in the manifest of the run directory this process holds locked (the innermost
    one containing ``path``) that ``path`` was just written by this tool, with its size and
    modification time. A file outside every locked run directory is not recorded."""
    path = Path(path).absolute()
    for root in reversed(_ACTIVE):
        try:
            rel = path.relative_to(root).as_posix()
        except ValueError:
            continue
        if rel in _INTERNAL:
            return
        try:  # a record lost (a full disk) only makes --overwrite refuse that file later
            st = os.stat(path)
            stamp = "-\t-" if rel in _MUTABLE else f"{st.st_size}\t{st.st_mtime_ns}"
            with open(root / MANIFEST_NAME, "a", encoding="utf-8") as f:
                f.write(f"{rel}\t{stamp}\n")
        except OSError as err:
            log.debug("manifest of %s: %s not recorded (%s)", root, rel, err)
        return


def read_manifest(out_dir: Path) -> dict[str, tuple[str, str]]:
    """{relative path: (size, mtime_ns)} of the manifest's last record of each file (``-``
    for files rewritten in place); a torn last line (``kill -9``) is ignored."""
    try:
        text = (Path(out_dir) / MANIFEST_NAME).read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        return {}
    held: dict[str, tuple[str, str]] = {}
    for line in text.splitlines():
        parts = line.split("\t")
        if len(parts) == 3:
            held[parts[0]] = (parts[1], parts[2])
    return held


def unwritten_files(out_dir: Path) -> list[str]:
    """Files under ``out_dir`` with a run's names that the manifest does not hold as they
    are now (written by someone else, or changed since this tool wrote them), sorted."""
    out_dir = Path(out_dir)
    held = read_manifest(out_dir)
    bad = []
    for rel, plain in _entries(out_dir):
        if not plain or not is_own(rel) or rel in _INTERNAL:
            continue
        rec = held.get(rel)
        if rec is None:
            bad.append(rel)
        elif rec != ("-", "-"):
            st = os.stat(out_dir / rel)
            if rec != (str(st.st_size), str(st.st_mtime_ns)):
                bad.append(rel)
    for sub in nested_runs(out_dir):
        rel = sub.relative_to(out_dir).as_posix()
        bad += [f"{rel}/{r}" for r in unwritten_files(sub)]
    return sorted(bad)


def nested_runs(out_dir: Path) -> list[Path]:
    """The run directories inside ``out_dir``: subfolders (not links) that hold a manifest of
    their own (the particle run of a runout chain, ``coupling.trigrs.runout``). Each keeps its
    own manifest; :func:`foreign_files`, :func:`unwritten_files` and :func:`clear_run_files`
    judge its files by it."""
    out = []
    for root, dirs, _ in os.walk(out_dir):
        keep = []
        for d in dirs:
            p = Path(root) / d
            if not p.is_symlink() and (p / MANIFEST_NAME).is_file():
                out.append(p)
            else:
                keep.append(d)
        dirs[:] = keep
    return out


def _entries(out_dir: Path):
    """(relative path, is a plain file) of every file, link and empty directory below, not
    descending into nested run directories (:func:`nested_runs`)."""
    for root, dirs, files in os.walk(out_dir):  # never descends into linked directories
        dirs[:] = [d for d in dirs if (Path(root) / d).is_symlink()
                   or not (Path(root) / d / MANIFEST_NAME).is_file()]
        rel_root = Path(root).relative_to(out_dir)
        for name in files:
            yield (rel_root / name).as_posix(), not (Path(root) / name).is_symlink()
        for d in dirs:
            if (Path(root) / d).is_symlink():
                yield (rel_root / d).as_posix(), False
        if not dirs and not files and Path(root) != out_dir:
            yield rel_root.as_posix() + "/", False


def foreign_files(out_dir: Path) -> list[str]:
    """Entries under ``out_dir`` that no run writes (links and other folders' files included),
    as sorted relative paths."""
    out_dir = Path(out_dir)
    bad = [rel for rel, plain in _entries(out_dir)
           if not (plain and is_own(rel)) and rel[:-1] not in OWN_DIRS]
    for sub in nested_runs(out_dir):
        rel = sub.relative_to(out_dir).as_posix()
        bad += [f"{rel}/{r}" for r in foreign_files(sub)]
    return sorted(bad)


def clear_run_files(out_dir: Path) -> int:
    """Remove the files a run wrote (not the lock or the reserve) and its emptied folders;
    returns the number of files removed."""
    out_dir = Path(out_dir)
    n = 0
    for sub in nested_runs(out_dir):
        n += clear_run_files(sub)
        for name in (LOCK_NAME, RESERVE_NAME):
            with contextlib.suppress(FileNotFoundError):
                (sub / name).unlink()
        with contextlib.suppress(OSError):
            sub.rmdir()
    for rel, plain in list(_entries(out_dir)):
        if plain and is_own(rel) and rel not in (LOCK_NAME, RESERVE_NAME):
            (out_dir / rel).unlink()
            n += rel != MANIFEST_NAME
    for d in OWN_DIRS:
        p = out_dir / d
        if p.is_dir() and not p.is_symlink() and not any(p.iterdir()):
            p.rmdir()
    return n


def _content(out_dir: Path) -> list[Path]:
    return [p for p in out_dir.iterdir() if p.name not in (LOCK_NAME, RESERVE_NAME)]


def check_out_dir(out_dir: Path, create: bool = True) -> Path:
    """``out_dir`` must be a directory or not exist yet; create it (and its parents). With
    ``create=False`` (``--resume``) it must exist."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise RunDirError(f"out={str(out_dir)!r} is invalid: it exists and is not a directory")
    if not create and not out_dir.is_dir():
        raise RunDirError(f"out={str(out_dir)!r} is invalid for --resume: no such directory "
                          "(no checkpoints to continue from)")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RunDirError(f"out={str(out_dir)!r} is invalid: cannot create it "
                          f"({describe_os_error(err)})") from err
    if not os.access(out_dir, os.W_OK | os.X_OK):
        ro = os.statvfs(out_dir).f_flag & os.ST_RDONLY
        raise RunDirError(f"out={str(out_dir)!r} is invalid: the directory is not writable"
                          + (" (Read-only file system)" if ro else ""))
    return out_dir


def prepare(out_dir: Path, *, overwrite: bool = False, resume: bool = False) -> None:
    """Check a locked ``out_dir`` for a new run (empty, or cleared with ``overwrite``)."""
    out_dir = Path(out_dir)
    if resume:
        return
    if not _content(out_dir):
        return
    if not overwrite:
        raise RunDirError(f"out={str(out_dir)!r} is invalid: the directory exists and is not "
                          "empty; pass --overwrite to replace its run files or --resume to "
                          "continue it")
    foreign = foreign_files(out_dir)
    if foreign:
        raise RunDirError(f"out={str(out_dir)!r} is invalid for --overwrite: it holds files no "
                          f"run writes ({len(foreign)}, the first: {foreign[0]!r}); refusing to "
                          "touch it - choose another --out or move them away")
    changed = unwritten_files(out_dir)
    if changed:
        raise RunDirError(f"out={str(out_dir)!r} is invalid for --overwrite: it holds files "
                          f"this tool did not write or that were changed since "
                          f"({len(changed)}, the first: {changed[0]!r}); refusing to touch "
                          "it - choose another --out or move them away")
    n = clear_run_files(out_dir)
    log.info("--overwrite: removed %d files of the previous run in %s", n, out_dir)


class RunDirLock:
    """Exclusive ``flock`` on ``DIR/.rainslide.lock`` (the holder's pid written in it)."""

    def __init__(self, out_dir: Path, what: str = "run", *, chain: bool = False):
        self.path = Path(out_dir) / LOCK_NAME
        self.what = what
        self.chain = chain
        self._fd: int | None = None
        self._inner = False

    def __enter__(self) -> RunDirLock:
        """Take the lock. A ``chain`` lock (a chain of tools in one process,
        ``coupling.trigrs.runout``) lets the tools it calls enter the same directory again
        without a second lock; any other holder, this process included, is refused."""
        import fcntl

        if self.path.parent.absolute() in _CHAINED:
            self._inner = True
            return self

        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            raise RunDirError(f"out={str(self.path.parent)!r} is invalid: cannot create its "
                              f"lock file ({describe_os_error(err)})") from err
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            try:
                holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            finally:
                os.close(fd)
            raise RunDirError(f"out={str(self.path.parent)!r} is invalid: it is in use by "
                              f"another rainslide process (pid {holder}); wait for it to "
                              "finish or choose another --out") from err
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {self.what}\n".encode(), 0)
        self._fd = fd
        _ACTIVE.append(self.path.parent.absolute())
        if self.chain:
            _CHAINED.append(self.path.parent.absolute())
        return self

    def __exit__(self, *exc) -> bool:
        if self._inner:
            self._inner = False
            return False
        if self._fd is not None:
            with contextlib.suppress(OSError):  # a released lock holds no pid: a refused run
                os.ftruncate(self._fd, 0)  # leaves the file as it found it
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None
            _ACTIVE.remove(self.path.parent.absolute())
            if self.chain:
                _CHAINED.remove(self.path.parent.absolute())
        return False


class SpaceReserve:
    """A file of :data:`RESERVE_BYTES` allocated up front and freed when the disk is full."""

    def __init__(self, out_dir: Path):
        self.path = Path(out_dir) / RESERVE_NAME

    def take(self) -> bool:
        """Allocate the reserve; False (logged) where the disk is already too full."""
        try:
            with open(self.path, "wb") as f:
                os.posix_fallocate(f.fileno(), 0, RESERVE_BYTES)
            return True
        except OSError as err:
            log.warning("no space reserve in %s: %s", self.path.parent, describe_os_error(err))
            self.release()
            return False

    def release(self) -> None:
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass


_SPACE = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


def is_space_error(err: OSError) -> bool:
    return getattr(err, "errno", None) in _SPACE


def free_bytes(path: Path) -> int | None:
    """Free bytes on the filesystem holding ``path`` (its nearest existing parent)."""
    p = Path(path)
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        return shutil.disk_usage(p).free
    except OSError:
        return None


def _size(n: int | None) -> str:
    if n is None:
        return "unknown"
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError


def describe_os_error(err: OSError, where: Path | None = None) -> str:
    """One line: what failed, on which path (``where``, the directory written into, when the
    error names no file), and the free space where the disk is full."""
    path = err.filename or ""
    what = err.strerror or str(err)
    if path:
        line = f"{what}: {str(path)!r}"
    elif where is not None:
        line, path = f"{what} (writing into {str(where)!r})", where
    else:
        line = what
    if is_space_error(err) and path:
        line += f" (free space there: {_size(free_bytes(Path(path)))})"
    return line
