"""The files of a run directory (the contract with ``coupling.analysis.sections``).

::

    DIR/summary.json        resolved scene, versions, first trigger, final state, status
    DIR/timeseries.csv      step,time,mean_ke,mean_vx,mean_vy,mean_vz,n_mobile,mean_theta,mean_mu_D,
                            mean_vx_mobile,mobile_wet_mass,base_fraction,mean_mu_D_base
                            (the last four: eq. 18's terms as the particle model applies them,
                            dem.effective.applied_terms; NaN with no mobile particle)
    DIR/triggers.csv        particle,trigger_time,x0,y0,z0,radius,mass
    DIR/particles.pvd       ParaView collection of DIR/snapshots/particles_NNNNNN.vtu
    DIR/columns.npz         z, t, theta (nt, ncol, nz+1) k-scaled, xy (ncol, 2), k (ncol,);
                            runs with particles also fs (nt, ncol, nz+1), t_fs_below_1,
                            z_fs_min (ncol,): the factor of safety (coupling.run.safety)
    DIR/columns.xdmf + .h5  the same as a meshio XDMF time series (one polyline per column)
    DIR/columns.nc          the same as CF-1.8 NetCDF (coupling.run.columns_nc)
    DIR/checkpoints/step_NNNNNNNNN.npz (+ .sha256, its checksum)
    DIR/run.log

Floats in the CSV files are written with ``repr`` so a value read back is the value written,
bit for bit (this is what makes a resumed run's files identical to an uninterrupted one's).
Every file is written atomically (:func:`atomic_path`: a temporary beside it, fsync, rename),
so a crash or a full disk leaves the previous version or none, never a half-written file.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import logging
import math
import os
import platform
import re
from collections.abc import Iterator
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from coupling.io import rundir

log = logging.getLogger(__name__)

TIMESERIES_COLUMNS = ["step", "time", "mean_ke", "mean_vx", "mean_vy", "mean_vz", "n_mobile",
                      "mean_theta", "mean_mu_D"]
#: appended after TIMESERIES_COLUMNS' first nine (whose bits they leave alone): the terms of
#: eq. (18) over the mobile particles (:func:`dem.effective.applied_terms`)
SLIDING_COLUMNS = ["mean_vx_mobile", "mobile_wet_mass", "base_fraction", "mean_mu_D_base"]
TIMESERIES_COLUMNS += SLIDING_COLUMNS
TRIGGER_COLUMNS = ["particle", "trigger_time", "x0", "y0", "z0", "radius", "mass"]


def _fmt(v) -> str:
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return repr(float(v))


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix) to write; on success it is flushed
    to disk and renamed over ``path``, on failure removed (no partial file is ever left)."""
    path = Path(path)
    tmp = path.with_name(f"{path.stem}.tmp{path.suffix}")
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException as err:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(err, OSError):
            raise _named(err, path) from err
        raise
    _fsync_dir(path.parent)
    rundir.note_written(path)


def _named(err: OSError, path: Path) -> OSError:
    """``err`` naming ``path`` (a failed write() names no file of its own)."""
    if err.filename is not None or err.errno is None:
        return err
    return type(err)(err.errno, err.strerror, str(path))


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def _atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(Path(path), text.encode())


# ------------------------------------------------------------------------------------------
class TimeSeries:
    """``timeseries.csv``: rows buffered in memory, the file rewritten atomically on
    :meth:`flush` (at checkpoints and at the end; so it never holds a partial row)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._rows: list[str] = []
        if not self.path.exists():
            _atomic_write_text(self.path, ",".join(TIMESERIES_COLUMNS) + "\n")

    def add(self, step: int, time: float, mean_ke: float, mean_v, n_mobile: int,
            mean_theta: float, mean_mu_d: float, sliding=None) -> None:
        """One row; ``sliding``: the values of :data:`SLIDING_COLUMNS` (NaN when omitted)."""
        sliding = [math.nan] * len(SLIDING_COLUMNS) if sliding is None else list(sliding)
        if len(sliding) != len(SLIDING_COLUMNS):
            raise ValueError(f"sliding={sliding!r} must hold {len(SLIDING_COLUMNS)} values "
                             f"({', '.join(SLIDING_COLUMNS)})")
        vals = [step, time, mean_ke, mean_v[0], mean_v[1], mean_v[2], int(n_mobile), mean_theta,
                mean_mu_d, *sliding]
        self._rows.append(",".join(_fmt(v) for v in vals) + "\n")

    def flush(self) -> None:
        if self._rows:
            _atomic_write_text(self.path, self.path.read_text() + "".join(self._rows))
            self._rows.clear()

    def truncate_after(self, step: int, every: int, final: int | None = None) -> None:
        """Keep the rows a run that never stopped would have up to ``step``.

        Rows after ``step`` (what a resume from ``step`` rewrites) and the extra final row of
        a run that ended off the ``every`` grid are dropped, unless that row is at ``final``
        (the last step of the run being resumed).
        """
        self._rows.clear()
        lines = self.path.read_text().splitlines(keepends=True)

        def keep_row(ln: str) -> bool:
            s = int(ln.split(",", 1)[0])
            return s <= step and (s % every == 0 or s == final)

        keep = [lines[0]] + [ln for ln in lines[1:] if ln.strip() and keep_row(ln)]
        _atomic_write_text(self.path, "".join(keep))


def write_triggers(path: Path, trigger_times: np.ndarray, positions0: np.ndarray,
                   radii: np.ndarray, masses: np.ndarray) -> int:
    """``triggers.csv``: one row per particle that ever became mobile; returns the row count."""
    tt = np.asarray(trigger_times, dtype=float)
    idx = np.flatnonzero(np.isfinite(tt))
    lines = [",".join(TRIGGER_COLUMNS) + "\n"]
    for i in idx:
        x, y, z = positions0[i]
        lines.append(",".join(_fmt(v) for v in (int(i), tt[i], x, y, z, radii[i], masses[i]))
                     + "\n")
    _atomic_write_text(Path(path), "".join(lines))
    return idx.size


# ------------------------------------------------------------------------------------------
def snapshot_name(step: int) -> str:
    return f"particles_{step:06d}.vtu"


def write_vtu(path: Path, positions: np.ndarray, point_data: dict[str, np.ndarray]) -> None:
    """One particle snapshot as a VTU of ``vertex`` cells (meshio)."""
    import meshio

    n = positions.shape[0]
    cells = [("vertex", np.arange(n, dtype=np.int64).reshape(-1, 1))]
    mesh = meshio.Mesh(np.asarray(positions, dtype=float), cells,
                       point_data={k: np.asarray(v) for k, v in point_data.items()})
    with atomic_path(Path(path)) as tmp:
        meshio.write(tmp, mesh, file_format="vtu")


def snapshot_point_data(velocities, mobile, theta, radii, masses, trigger_times) -> dict:
    """The point data of a snapshot (``trigger_time`` NaN for a particle that never moved)."""
    tt = np.asarray(trigger_times, dtype=float)
    return {
        "mobile": np.asarray(mobile).astype(np.int32),
        "velocity": np.asarray(velocities, dtype=float),
        "theta": np.asarray(theta, dtype=float),
        "radius": np.asarray(radii, dtype=float),
        "mass": np.asarray(masses, dtype=float),
        "trigger_time": np.where(np.isfinite(tt), tt, np.nan),
        "id": np.arange(tt.size, dtype=np.int64),
    }


def write_pvd(path: Path, entries: list[tuple[float, str]]) -> None:
    """A ParaView collection listing ``(time, relative file)`` entries."""
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "  <Collection>"]
    for t, f in entries:
        lines.append(f'    <DataSet timestep="{float(t)!r}" group="" part="0" '
                     f'file={quoteattr(f)}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    _atomic_write_text(Path(path), "\n".join(lines))


def read_pvd(path: Path) -> list[tuple[float, str]]:
    """The ``(time, file)`` entries of a .pvd written by :func:`write_pvd`."""
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]


# ------------------------------------------------------------------------------------------
_COLUMN_BASE = ("z", "t", "theta", "xy", "k")
"""The arrays every ``columns.npz`` holds, in its order (the rest: a run's extras)."""


class ColumnsRecorder:
    """Column profiles at fixed steps, kept in a memory-mapped scratch file until the end.

    Frame ``i`` is the state at step ``i * every`` (with ``at_end``, one more frame at the
    last step when ``every`` does not divide it: a hydrology-only run ends at ``t_end``); a
    resumed run rewrites the frames after its checkpoint, so the final ``columns.npz`` is the
    uninterrupted run's. The scratch file's
    blocks are allocated up front (``posix_fallocate``): a disk too small is an ``OSError`` here,
    never a SIGBUS from a memory-mapped page that finds no room later.
    """

    def __init__(self, run_dir: Path, every: int, total_steps: int, ncol: int, nz1: int,
                 dt: float, resume: bool = False, at_end: bool = False):
        self.path = Path(run_dir) / "columns.scratch.npy"
        self.every = int(every)
        self.dt = float(dt)
        self.total, self.at_end = int(total_steps), bool(at_end)
        steps = list(range(0, self.total + 1, self.every))
        #: the step of each frame
        self.frame_steps = np.array(steps + ([self.total] if at_end and steps[-1] != self.total
                                             else []), dtype=np.int64)
        nframes = len(self.frame_steps)
        shape = (nframes, ncol, nz1)
        old = None
        if resume and self.path.exists():
            old = np.load(self.path, mmap_mode="r")
        elif resume and (Path(run_dir) / "columns.npz").exists():
            with np.load(Path(run_dir) / "columns.npz") as f:
                old = f["theta"]
        new = self.path.with_suffix(".tmp.npy")
        try:
            self._mm = np.lib.format.open_memmap(new, mode="w+", dtype=np.float64, shape=shape)
            with open(new, "r+b") as f:
                os.posix_fallocate(f.fileno(), 0, os.fstat(f.fileno()).st_size)
        except BaseException as err:
            self._mm = None
            with contextlib.suppress(OSError):
                new.unlink()
            if isinstance(err, OSError):
                raise _named(err, self.path) from err
            raise
        if old is not None:
            n = min(old.shape[0], nframes)
            self._mm[:n] = old[:n]
            del old
        os.replace(new, self.path)
        rundir.note_written(self.path)
        self.steps: list[int] = []

    def due(self, step: int) -> bool:
        return self.every > 0 and (step % self.every == 0
                                   or (self.at_end and step == self.total))

    def index(self, step: int) -> int:
        """The frame of ``step`` (a step :meth:`due`)."""
        return int(np.searchsorted(self.frame_steps, step, side="left"))

    def count(self, last_step: int) -> int:
        """The number of frames up to ``last_step``."""
        return int(np.searchsorted(self.frame_steps, last_step, side="right"))

    def record(self, step: int, theta_cols: np.ndarray) -> None:
        i = self.index(step)
        if i < self._mm.shape[0]:
            self._mm[i] = theta_cols

    def frames(self, last_step: int) -> tuple[np.ndarray, np.ndarray]:
        """(t, theta) of the frames up to ``last_step``: (nt,), (nt, ncol, nz+1)."""
        n = self.count(last_step)
        return self.frame_steps[:n] * self.dt, np.array(self._mm[:n])

    def arrays(self, last_step: int, z: np.ndarray, xy: np.ndarray, k: np.ndarray,
               extra: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """The arrays of ``columns.npz`` up to ``last_step``, in its order: z, t, theta, xy,
        k and the ``extra`` arrays (what :meth:`write` writes, and ``columns.nc`` is made of)."""
        t, theta = self.frames(last_step)
        self._mm.flush()
        return {"z": np.asarray(z, float), "t": t, "theta": theta,
                "xy": np.asarray(xy, float), "k": np.asarray(k, float), **(extra or {})}

    def write(self, run_dir: Path, arrays: dict[str, np.ndarray],
              write_xdmf: bool = True) -> list[Path]:
        """Write ``columns.npz`` (and the XDMF series) of :meth:`arrays`; the arrays after k
        shaped like theta go into the XDMF too."""
        out = Path(run_dir) / "columns.npz"
        with atomic_path(out) as tmp:
            np.savez_compressed(tmp, **arrays)
        paths = [out]
        if write_xdmf:
            z, t, theta, xy = (arrays[n] for n in ("z", "t", "theta", "xy"))
            fields = {name: a for name, a in arrays.items()
                      if name not in _COLUMN_BASE and np.shape(a) == theta.shape}
            paths += write_columns_xdmf(Path(run_dir) / "columns.xdmf", z, t, theta, xy,
                                        fields)
        return paths

    def finish(self, run_dir: Path, last_step: int, z: np.ndarray, xy: np.ndarray,
               k: np.ndarray, write_xdmf: bool = True,
               extra: dict[str, np.ndarray] | None = None) -> list[Path]:
        """Write ``columns.npz`` (and the XDMF series) of the frames up to ``last_step``;
        ``extra`` arrays go into the npz too, and those shaped like theta into the XDMF."""
        return self.write(run_dir, self.arrays(last_step, z, xy, k, extra), write_xdmf)

    def close(self, delete: bool = False) -> None:
        if self._mm is None:
            return
        self._mm.flush()
        self._mm = None
        if delete and self.path.exists():
            self.path.unlink()


def write_columns_xdmf(path: Path, z: np.ndarray, t: np.ndarray, theta: np.ndarray,
                       xy: np.ndarray, fields: dict[str, np.ndarray] | None = None
                       ) -> list[Path]:
    """The columns as a meshio XDMF time series (``columns.xdmf`` + ``columns.h5``): theta and
    the ``fields`` of theta's shape (e.g. ``fs``, the factor of safety) as point data.

    One polyline per column, its points at (x, y, L - z): depth z below the surface turned into
    height above the base plane, the particles' frame (base at 0), so columns and particles
    overlay in ParaView. The HDF5 file is named relative to the ``.xdmf``, so meshio and
    ParaView read it from any working directory.
    """
    import meshio

    path = Path(path)
    z = np.asarray(z, float)
    ncol, nz1 = theta.shape[1], theta.shape[2]
    pts = np.zeros((ncol * nz1, 3))
    pts[:, 0] = np.repeat(xy[:, 0], nz1)
    pts[:, 1] = np.repeat(xy[:, 1], nz1)
    pts[:, 2] = np.tile(z[-1] - z, ncol)
    base = np.arange(ncol)[:, None] * nz1
    seg = np.stack([base + np.arange(nz1 - 1)[None, :], base + np.arange(1, nz1)[None, :]],
                   axis=-1).reshape(-1, 2)
    h5 = path.with_suffix(".h5")
    tmp_x, tmp_h5 = path.with_name(f"{path.stem}.tmp.xdmf"), h5.with_name(f"{h5.stem}.tmp.h5")
    cwd = os.getcwd()
    try:
        # meshio writes the .h5 into the working directory, under the .xdmf's stem
        os.chdir(path.parent)
        with meshio.xdmf.TimeSeriesWriter(tmp_x.name) as w:
            w.write_points_cells(pts, [("line", seg)])
            for i, ti in enumerate(t):
                data = {"theta": theta[i]} | {k: v[i] for k, v in (fields or {}).items()}
                w.write_data(float(ti), point_data={k: np.ascontiguousarray(
                    np.asarray(v, dtype=float).reshape(-1)) for k, v in data.items()})
        os.chdir(cwd)
        text = tmp_x.read_text().replace(f">{tmp_h5.name}:", f">{h5.name}:")
        with open(tmp_h5, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp_h5, h5)
        rundir.note_written(h5)
        _atomic_write_text(path, text)
    finally:
        os.chdir(cwd)
        for f in (tmp_x, tmp_h5):
            with contextlib.suppress(OSError):
                f.unlink()
    return [path, h5]


# ------------------------------------------------------------------------------------------
_CKPT = re.compile(r"^step_(\d{9})\.npz$")
_NONE = "@none"  # suffix of a key whose value was None


def _flatten(prefix: str, d: dict, out: dict) -> None:
    for k, v in d.items():
        key = f"{prefix}/{k}"
        if isinstance(v, dict):
            _flatten(key, v, out)
        elif v is None:
            out[key + _NONE] = np.zeros(0)
        else:
            a = np.asarray(v)
            if a.dtype == object:
                raise ValueError(f"state[{key!r}] of type {type(v).__name__} is invalid: a "
                                 "checkpoint holds numbers, strings and arrays of them")
            out[key] = a


def _unflatten(flat: dict, prefix: str) -> dict:
    out: dict = {}
    for key, v in flat.items():
        parts = key.split("/")
        if parts[0] != prefix:
            continue
        d = out
        for p in parts[1:-1]:
            d = d.setdefault(p, {})
        name = parts[-1]
        if name.endswith(_NONE):
            d[name[:-len(_NONE)]] = None
        else:
            d[name] = v.item() if v.ndim == 0 and v.dtype.kind in "biufUS" else v
    return out


def checkpoint_path(run_dir: Path, step: int) -> Path:
    return Path(run_dir) / "checkpoints" / f"step_{step:09d}.npz"


class CheckpointError(ValueError):
    """A checkpoint file that fails its checksum or cannot be read."""


def _sha_path(path: Path) -> Path:
    return Path(path).with_name(Path(path).name + ".sha256")


def save_checkpoint(run_dir: Path, step: int, dem_state: dict | None, hydro_state: dict,
                    meta: dict, keep: int = 3, arrays: dict | None = None) -> Path:
    """Write ``checkpoints/step_NNNNNNNNN.npz`` atomically with its SHA-256 beside it
    (``.npz.sha256``) and keep the latest ``keep``.

    ``arrays`` are the run's own arrays (e.g. the water content last handed to the DEM).
    """
    flat: dict[str, np.ndarray] = {}
    if dem_state is not None:
        _flatten("dem", dem_state, flat)
    _flatten("hydro", hydro_state, flat)
    _flatten("run", arrays or {}, flat)
    flat["meta"] = np.asarray(json.dumps(meta))
    path = checkpoint_path(run_dir, step)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, **flat)
    data = buf.getvalue()
    atomic_write_bytes(path, data)
    _atomic_write_text(_sha_path(path), hashlib.sha256(data).hexdigest() + "\n")
    for old in list_checkpoints(run_dir)[:-keep]:
        old.unlink()
        with contextlib.suppress(FileNotFoundError):
            _sha_path(old).unlink()
    return path


def list_checkpoints(run_dir: Path) -> list[Path]:
    """The checkpoint files of a run directory, oldest first (valid or not)."""
    d = Path(run_dir) / "checkpoints"
    if not d.is_dir():
        return []
    return sorted(p for p in d.iterdir() if _CKPT.match(p.name))


def load_checkpoint(path: Path) -> tuple[dict | None, dict, dict]:
    """(dem state or None, hydro state, meta) of a checkpoint file; meta["arrays"] holds the
    run's own arrays. Raises :class:`CheckpointError` if the file fails its checksum (where
    one was written) or cannot be read."""
    path = Path(path)
    try:
        data = path.read_bytes()
        sha = _sha_path(path)
        if sha.exists():
            want = sha.read_text().strip()
            got = hashlib.sha256(data).hexdigest()
            if got != want:
                raise CheckpointError(f"checkpoint {path.name} is corrupt: SHA-256 {got[:12]}... "
                                      f"differs from the {want[:12]}... written with it")
        with np.load(io.BytesIO(data), allow_pickle=False) as f:
            flat = {k: f[k] for k in f.files}
        meta = json.loads(str(flat.pop("meta")))
    except CheckpointError:
        raise
    except Exception as err:  # noqa: BLE001 - zip, CRC, EOF, JSON, key errors all mean corrupt
        raise CheckpointError(f"checkpoint {path.name} cannot be read: "
                              f"{type(err).__name__}: {err}") from err
    meta["arrays"] = _unflatten(flat, "run")
    dem_state = _unflatten(flat, "dem") if any(k.startswith("dem/") for k in flat) else None
    return dem_state, _unflatten(flat, "hydro"), meta


def latest_valid_checkpoint(run_dir: Path) -> tuple[Path, tuple[dict | None, dict, dict],
                                                    list[str]]:
    """The newest checkpoint that loads, its contents, and why each newer one was skipped.

    Raises :class:`CheckpointError` naming every reason when none is valid.
    """
    skipped: list[str] = []
    for path in reversed(list_checkpoints(run_dir)):
        try:
            return path, load_checkpoint(path), skipped
        except CheckpointError as err:
            log.warning("%s", err)
            skipped.append(str(err))
    where = Path(run_dir) / "checkpoints"
    if not skipped:
        raise CheckpointError(f"{str(where)!r} holds no checkpoints/step_*.npz")
    raise CheckpointError(f"no valid checkpoint in {str(where)!r}: " + "; ".join(skipped))


# ------------------------------------------------------------------------------------------
def versions() -> dict[str, str]:
    """Versions of everything a result depends on."""
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for name in ("rainslide", "numpy", "scipy", "taichi", "meshio"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = "unknown"
    return out


def _json_safe(v):
    if isinstance(v, dict):
        return {str(k): _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    if isinstance(v, np.ndarray):
        return _json_safe(v.tolist())
    if isinstance(v, (np.floating, float)):
        v = float(v)
        if math.isfinite(v):
            return v
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, np.integer):
        return int(v)
    return v


def write_summary(path: Path, summary: dict) -> None:
    """``summary.json`` (non-finite floats become null / "inf" so any JSON reader reads it)."""
    _atomic_write_text(Path(path), json.dumps(_json_safe(summary), indent=2) + "\n")
