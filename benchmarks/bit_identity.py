"""Bit-identity check for refactors: run the packaged scenes and every example for a few
steps and compare the bytes of their outputs with a recorded reference.

    python benchmarks/bit_identity.py --record /tmp/ref      # on the commit before the change
    python benchmarks/bit_identity.py --check /tmp/ref       # after it: exit 1 on any difference

Each case is ``python -m coupling run SCENE --steps N -q`` into ``DIR/<case>/``; the
reference is ``DIR/manifest.json``: the SHA-256 of every output file (``timeseries.csv``,
``triggers.csv``, ``columns.npz``, the VTU snapshots and ``.pvd``, ``terrain.vtu``, the
runout maps) and the physical fields of ``summary.json`` (first trigger, triggered fraction,
final velocity, steps, time, exchanges, status, the resolved scene). Wall times, versions,
logs, checkpoints (they carry no extra result) and HDF5 files (``.h5``, ``.nc``: their
headers hold times) are left out. ``--full`` adds the whole Simulation 1 (10^5 steps,
minutes). Prints a table and writes the comparison as JSON beside the run directories.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: (case, scene, steps, --set overrides)
CASES = [
    ("simulation1", "simulation1", 3000, []),
    ("simulation2", "simulation2", 2000, []),
    ("simulation1_fractional", "simulation1", 600,
     ["hydro.equation=fractional", "hydro.beta=1.8", "hydro.alpha=0.8",
      "hydro.method=caputo-abm"]),
    ("hyetograph", "examples/hyetograph.toml", 1500, []),
    ("hyetograph_flux", "examples/hyetograph_flux.toml", 1500, []),
    ("richards", "examples/richards.toml", 600, []),
    ("hillslope", "examples/hillslope.toml", 3000, []),
    ("hydro_fractal", "HYDRO", None, []),
    ("simulation1_first_trigger", "simulation1", 3000, ["scene.mode=first_trigger"]),
]
#: a hydrology-only scene (the packaged scenes are coupled): Simulation 1's column, 300 columns
HYDRO = """
[scene]
mode = "hydro"
[rain]
a = 1.0
duration = 1.0
[hydro]
alpha = 1.0
beta = 2.5
D = 100.0
L = 10.0
nz = 100
dt = 0.001
t_end = 3.0
k_sigma = 0.2
columns = [30, 10]
[output]
columns_every = 50
"""
FULL = [("simulation1_full", "simulation1", None, [])]

SKIP_SUFFIXES = (".h5", ".nc", ".log", ".sha256", ".lock", ".reserve")  # .nc: HDF5 too
SUMMARY_KEYS = ("first_trigger_time", "triggered_fraction", "final_mean_velocity", "steps",
                "time", "exchanges", "status", "n_particles", "mode", "scene",
                "water_balance", "left_domain")


def digest(run_dir: Path) -> dict:
    """The hashes of a run directory's result files and its summary's physical fields."""
    out: dict = {"files": {}, "summary": {}}
    for p in sorted(run_dir.rglob("*")):
        rel = p.relative_to(run_dir).as_posix()
        if (not p.is_file() or rel.startswith(("checkpoints/", ".")) or rel == "summary.json"
                or p.name.endswith(SKIP_SUFFIXES + (".toml",))):
            continue
        out["files"][rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    summary_path = run_dir / "summary.json"
    if summary_path.exists():
        summary = json.loads(summary_path.read_text())
        out["summary"] = {k: summary[k] for k in SUMMARY_KEYS if k in summary}
    return out


def run_case(case: str, scene: str, steps: int | None, sets: list[str], base: Path) -> dict:
    """Run one case into ``base/case`` (replacing it) and return its digest and wall time."""
    out = base / case
    if scene == "HYDRO":
        scene = str(base / f"{case}.toml")
        Path(scene).write_text(HYDRO)
    cmd = [sys.executable, "-m", "coupling", "run", scene, "--out", str(out), "--overwrite",
           "-q"]
    if steps is not None:
        cmd += ["--steps", str(steps)]
    for s in sets:
        cmd += ["--set", s]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"error": f"exit {proc.returncode}: {proc.stderr.strip()[-500:]}", "wall": wall}
    return {**digest(out), "wall": wall}


def compare(ref: dict, new: dict) -> list[str]:
    """Differences between two digests of one case, one line each."""
    if "error" in new or "error" in ref:
        return [new.get("error") or ref.get("error")]
    diffs = []
    for name in sorted(set(ref["files"]) | set(new["files"])):
        a, b = ref["files"].get(name), new["files"].get(name)
        if a != b:
            diffs.append(f"{name}: " + ("missing" if b is None else "new" if a is None
                                        else "differs"))
    for key in sorted(set(ref["summary"]) | set(new["summary"])):
        if ref["summary"].get(key) != new["summary"].get(key):
            diffs.append(f"summary.json[{key}] differs")
    return diffs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--record", metavar="DIR", help="run the cases and store the reference")
    g.add_argument("--check", metavar="DIR", help="run the cases and compare with DIR")
    ap.add_argument("--full", action="store_true", help="add the whole Simulation 1")
    ap.add_argument("--only", nargs="*", default=None, help="case names to run")
    ap.add_argument("--work", default=None,
                    help="where the runs of --check go (default: DIR/check)")
    args = ap.parse_args(argv)
    cases = CASES + (FULL if args.full else [])
    if args.only:
        cases = [c for c in cases if c[0] in args.only]
    ref_dir = Path(args.record or args.check)
    ref_dir.mkdir(parents=True, exist_ok=True)
    manifest_path = ref_dir / "manifest.json"
    reference = json.loads(manifest_path.read_text()) if args.check else {}
    base = ref_dir if args.record else Path(args.work or ref_dir / "check")
    base.mkdir(parents=True, exist_ok=True)
    results, failed = {}, False
    print(f"{'case':<28} {'wall s':>8}  result")
    for case, scene, steps, sets in cases:
        res = run_case(case, scene, steps, sets, base)
        results[case] = res
        if args.record:
            status = res.get("error", f"{len(res.get('files', {}))} files recorded")
        elif case not in reference:
            status = "no reference"
        else:
            diffs = compare(reference[case], res)
            failed |= bool(diffs)
            status = "identical" if not diffs else "; ".join(diffs)
        print(f"{case:<28} {res['wall']:>8.1f}  {status}", flush=True)
    if args.record:
        old = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
        manifest_path.write_text(json.dumps({**old, **results}, indent=1))
    else:
        (base / "comparison.json").write_text(json.dumps(results, indent=1))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
