"""LAMMPS peer of the Simulation-1 particle step (paper eqs. 10, 16) for the throughput benchmark.

What LAMMPS runs (``write_input``):

* ``atom_style sphere`` so that every atom carries its own mass (``rmass`` = density x volume;
  the data file gives each atom its diameter 1 and the density ``6 m / (pi D^3)`` that yields its
  Simulation-1 mass exactly); ``fix nve`` uses ``rmass`` and integrates translation only;
* ``pair_style table linear N`` with a table of eq. (10) (``eq10_radial_force``/``eq10_pair_energy``
  of ``numpy_peer``) on ``N`` points equally spaced in ``r^2`` (``RSQ``) between ``r_lo`` and
  ``L_r = sqrt 2``: LAMMPS's internal ``linear`` table is spaced in ``r^2`` too, so with the same
  ``N`` and bounds the file values are used unchanged (no spline resampling) and only linear
  interpolation between nodes happens. The force jumps at ``r = D`` (``k1`` repulsive to ``-k2``
  attractive); with ``N = 20000`` the one bin straddling ``D`` is ``~1e-4`` wide in ``r``, the
  only place the table deviates from eq. (10) by more than interpolation round-off;
* ``fix nve`` = velocity Verlet (two half-kicks and one drift per step, one force evaluation);
  the paper's Simulation 1 uses explicit Euler (eq. 14), also one force evaluation per step, so
  both are the same cost class (LAMMPS has no Euler integrator);
* ``boundary s s s`` (open, shrink-wrapped box; no periodic images), ``units lj``, no gravity,
  walls, friction or damping; ``neighbor <skin> bin``, ``neigh_modify every 1 delay 0 check yes``;
  ``thermo 0`` (thermo only at the start and the end of a run);
* an untimed warm-up ``run`` (setup, first neighbour build) then the timed ``run``; the time is
  LAMMPS's own ``Loop time`` of the timed run, which excludes setup.

``mpirun -np <ranks> --bind-to none`` (OpenMPI 4.1 here) with ``OMP_NUM_THREADS=1`` and
``OMPI_MCA_mpi_yield_when_idle=1`` (idle ranks yield the core instead of busy-polling; on a
shared, oversubscribed machine this is the difference between ~100 and ~1000 steps/s at N=3000).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from numpy_peer import (  # noqa: E402
    CUTOFF,
    DIAMETER,
    K1,
    K2,
    eq10_pair_energy,
    eq10_radial_force,
    jittered_grid,
)

log = logging.getLogger(__name__)

_LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
_CPU = re.compile(r"([0-9.]+)% CPU use with (\d+) MPI tasks")
_MEM = re.compile(r"Per MPI rank memory allocation \(min/avg/max\) = ([0-9.]+) \| ([0-9.]+) \| "
                  r"([0-9.]+) Mbytes")
_BREAK = re.compile(r"^(Pair|Neigh|Comm|Output|Modify|Other)\s*\|[^|]*\|[^|]*\|[^|]*\|[^|]*\|"
                    r"\s*([0-9.]+)\s*$", re.M)


def lammps_available() -> str | None:
    """Path of the ``lmp`` executable, or ``None``."""
    return shutil.which("lmp") or shutil.which("lmp_serial") or shutil.which("lmp_mpi")


def write_table(path: Path, n: int, r_lo: float, k1: float = K1, k2: float = K2,
                diameter: float = DIAMETER, cutoff: float = CUTOFF) -> None:
    """Write the eq.-(10) pair table (section ``EQ10``), ``n`` points equally spaced in ``r^2``."""
    if n < 2:
        raise ValueError(f"n={n!r} is out of range: must be >= 2")
    if not (0 < r_lo < diameter):
        raise ValueError(f"r_lo={r_lo!r} is out of range: must be in (0, {diameter})")
    rsq = np.linspace(r_lo * r_lo, cutoff * cutoff, n)
    r = np.sqrt(rsq)
    # the last node sits at L_r, where eq. (10) is still the attractive branch (r <= L_r, eq. 16)
    f = eq10_radial_force(np.minimum(r, np.nextafter(cutoff, 0)), k1, k2, diameter, cutoff)
    e = eq10_pair_energy(np.minimum(r, np.nextafter(cutoff, 0)), k1, k2, diameter, cutoff)
    lines = [
        "# eq. (10) of Martelloni et al.: F = k1 (r/D)^-2 (r<D, repulsive), -k2 (r/D)^-2 (r>=D)",
        f"# k1={k1} k2={k2} D={diameter} cutoff={cutoff}",
        "",
        "EQ10",
        f"N {n} RSQ {r_lo:.17g} {cutoff:.17g}",
        "",
    ]
    lines += [f"{k + 1} {r[k]:.17g} {e[k]:.17g} {f[k]:.17g}" for k in range(n)]
    path.write_text("\n".join(lines) + "\n")


def write_data(path: Path, positions: np.ndarray, masses: np.ndarray,
               diameter: float = DIAMETER) -> None:
    """Write an ``atom_style sphere`` data file: per-atom diameter and mass-giving density."""
    lo = positions.min(axis=0) - 2.0
    hi = positions.max(axis=0) + 2.0
    dens = masses / (math.pi / 6.0 * diameter**3)
    out = [
        "Simulation-1 particles (rainslide benchmark)",
        "",
        f"{len(positions)} atoms",
        "1 atom types",
        "",
        f"{lo[0]:.17g} {hi[0]:.17g} xlo xhi",
        f"{lo[1]:.17g} {hi[1]:.17g} ylo yhi",
        f"{lo[2]:.17g} {hi[2]:.17g} zlo zhi",
        "",
        "Atoms # sphere",
        "",
    ]
    out += [
        f"{k + 1} 1 {diameter:.17g} {dens[k]:.17g} {p[0]:.17g} {p[1]:.17g} {p[2]:.17g}"
        for k, p in enumerate(positions)
    ]
    path.write_text("\n".join(out) + "\n")


def write_input(path: Path, *, steps: int, warmup: int, dt: float, skin: float, table_n: int,
                cutoff: float = CUTOFF, dump_final: bool = True, repeats: int = 1) -> None:
    """Write the LAMMPS input script described in the module docstring."""
    txt = f"""# rainslide dem_throughput: eq. (10) pair table + fix nve, no other physics
units lj
dimension 3
boundary s s s
atom_style sphere
atom_modify map array
read_data data.eq10
pair_style table linear {table_n}
pair_coeff 1 1 table.eq10 EQ10 {cutoff:.17g}
neighbor {skin} bin
neigh_modify every 1 delay 0 check yes
timestep {dt}
fix 1 all nve
thermo_style custom step pe ke
thermo 0
run {warmup}
""" + f"run {steps}\n" * repeats
    if dump_final:
        txt += ("write_dump all custom final.dump id x y z modify sort id "
                "format float %.17g\n")
    path.write_text(txt)


def parse_log(text: str, skip_first: bool = True) -> dict:
    """Loop time, steps, atoms, memory and timing breakdown of the fastest timed ``run`` of a log.

    The first ``run`` (warm-up) is skipped when ``skip_first``; all timed loop times are kept in
    ``loop_times_s``.
    """
    starts = [m.start() for m in _LOOP.finditer(text)]
    loops = _LOOP.findall(text)
    if not loops:
        raise RuntimeError("no 'Loop time' line in the LAMMPS log")
    k0 = 1 if skip_first and len(loops) > 1 else 0
    times = [float(x[0]) for x in loops[k0:]]
    k = k0 + int(np.argmin(times))
    t, procs, steps, atoms = loops[k]
    rec = {"loop_time_s": float(t), "loop_times_s": times, "procs": int(procs),
           "steps": int(steps), "n": int(atoms)}
    mems = _MEM.findall(text)
    if mems:
        rec["mem_mbytes_per_rank_max"] = float(mems[-1][2])
    end = starts[k + 1] if k + 1 < len(starts) else len(text)
    chunk = text[starts[k]:end]
    rec["breakdown_pct"] = {a: float(v) for a, v in _BREAK.findall(chunk)}
    cpu = _CPU.search(chunk)
    if cpu:  # LAMMPS: mean over ranks of CPU time / loop wall time
        rec["cpu_pct"] = float(cpu.group(1))
        rec["cpu_s"] = rec["loop_time_s"] * rec["cpu_pct"] / 100.0 * int(cpu.group(2))
    return rec


def run_lammps(positions: np.ndarray, masses: np.ndarray, steps: int, *, warmup: int = 10,
               dt: float = 1e-3, skin: float = 0.2, ranks: int = 2, table_n: int = 20000,
               workdir: Path | None = None, timeout: float = 900.0, repeats: int = 1) -> dict:
    """Run the LAMMPS peer on ``ranks`` MPI ranks and return its timing record.

    ``warmup`` untimed steps, then ``repeats`` timed runs of ``steps``; the fastest counts.
    Adds ``positions_final`` (after ``warmup + repeats * steps``, sorted by atom id).
    """
    exe = lammps_available()
    if exe is None:
        raise RuntimeError("LAMMPS executable 'lmp' not found")
    positions = np.asarray(positions, dtype=np.float64)
    masses = np.asarray(masses, dtype=np.float64)
    tmp = None
    if workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="lmp_eq10_")
        workdir = Path(tmp.name)
    workdir.mkdir(parents=True, exist_ok=True)
    try:
        dmin = _min_distance(positions)
        r_lo = min(0.05, 0.5 * dmin)
        write_table(workdir / "table.eq10", table_n, r_lo)
        write_data(workdir / "data.eq10", positions, masses)
        write_input(workdir / "in.eq10", steps=steps, warmup=warmup, dt=dt, skin=skin,
                    table_n=table_n, repeats=repeats)
        cmd = [exe, "-in", "in.eq10", "-log", "log.lammps", "-screen", "none", "-nocite"]
        mpirun = shutil.which("mpirun") or shutil.which("mpiexec")
        if ranks > 1:
            if mpirun is None:
                raise RuntimeError("no mpirun/mpiexec for a multi-rank LAMMPS run")
            cmd = [mpirun, "-np", str(ranks), "--bind-to", "none", "--oversubscribe", *cmd]
        env = dict(os.environ, OMP_NUM_THREADS="1", OMPI_ALLOW_RUN_AS_ROOT="1",
                   OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMPI_MCA_rmaps_base_oversubscribe="1",
                   # yield instead of busy-polling: on a shared, loaded machine the polling
                   # ranks starve each other (measured 10x slower steps at load 7 on 2 cores)
                   OMPI_MCA_mpi_yield_when_idle="1")
        proc = subprocess.run(cmd, cwd=workdir, env=env, capture_output=True, text=True,
                              timeout=timeout, check=False)
        logtxt = (workdir / "log.lammps").read_text() if (workdir / "log.lammps").exists() else ""
        if proc.returncode != 0 or "Loop time" not in logtxt:
            raise RuntimeError(f"LAMMPS failed (rc={proc.returncode}): "
                               f"{(proc.stderr or '')[-800:]} {logtxt[-800:]}")
        rec = parse_log(logtxt)
        n = rec["n"]
        rec.update(engine="lammps", skin=skin, ranks=ranks, table_n=table_n, table_r_lo=r_lo,
                   wall_s=rec["loop_time_s"], steps_per_s=rec["steps"] / rec["loop_time_s"],
                   particle_steps_per_s=n * rec["steps"] / rec["loop_time_s"])
        if rec.get("cpu_s"):
            rec["steps_per_cpu_s"] = rec["steps"] / rec["cpu_s"]
        dump = workdir / "final.dump"
        if dump.exists():
            rec["positions_final"] = _read_dump(dump)
        return rec
    finally:
        if tmp is not None:
            tmp.cleanup()


def lammps_forces(positions: np.ndarray, masses: np.ndarray, *, table_n: int = 20000,
                  r_lo: float = 0.05, workdir: Path | None = None) -> np.ndarray:
    """Eq.-(10) forces as LAMMPS's tabulated pair style computes them (``run 0``, one rank).

    Used to check the table against ``numpy_peer.pair_forces``. Returns ``(N, 3)`` in input order.
    """
    exe = lammps_available()
    if exe is None:
        raise RuntimeError("LAMMPS executable 'lmp' not found")
    positions = np.asarray(positions, dtype=np.float64)
    with tempfile.TemporaryDirectory(prefix="lmp_eq10f_") as tmp:
        w = Path(workdir or tmp)
        w.mkdir(parents=True, exist_ok=True)
        write_table(w / "table.eq10", table_n, r_lo)
        write_data(w / "data.eq10", positions, np.asarray(masses, dtype=np.float64))
        write_input(w / "in.eq10", steps=0, warmup=0, dt=1e-3, skin=0.2, table_n=table_n,
                    dump_final=False)
        with open(w / "in.eq10", "a") as fh:
            fh.write("write_dump all custom forces.dump id fx fy fz modify sort id "
                     "format float %.17g\n")
        proc = subprocess.run([exe, "-in", "in.eq10", "-screen", "none", "-nocite"], cwd=w,
                              capture_output=True, text=True, timeout=300, check=False,
                              env=dict(os.environ, OMP_NUM_THREADS="1"))
        if proc.returncode != 0:
            raise RuntimeError(f"LAMMPS failed (rc={proc.returncode}): {proc.stdout[-800:]}")
        return _read_dump(w / "forces.dump")


def _min_distance(positions: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    d, _ = cKDTree(positions).query(positions, k=2)
    return float(d[:, 1].min())


def _read_dump(path: Path) -> np.ndarray:
    lines = path.read_text().splitlines()
    k = next(i for i, s in enumerate(lines) if s.startswith("ITEM: ATOMS"))
    a = np.loadtxt(lines[k + 1:])
    a = a[np.argsort(a[:, 0])]
    return a[:, 1:4]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="time the LAMMPS eq.-(10) peer on a jittered grid")
    ap.add_argument("--grid", type=int, nargs=3, default=[20, 15, 10])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--skin", type=float, default=0.2)
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--workdir", type=Path)
    args = ap.parse_args(argv)
    pos, _, m = jittered_grid(*args.grid)
    rec = run_lammps(pos, m, args.steps, skin=args.skin, ranks=args.ranks, workdir=args.workdir)
    rec.pop("positions_final", None)
    print(json.dumps(rec, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
