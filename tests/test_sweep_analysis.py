"""``rainslide analyze`` on a sweep folder (coupling.sweep.analysis): power-law fits per curve.

A synthetic sweep folder, written with the sweep module's own results.csv writer, holds
``first_trigger_time = c x^-1.5`` (c = 3 and 5 for two slope angles) and
``final_mean_velocity_x = 2 x^0.5`` times a tiny noise, plus two failed points: the analysis
must recover the exponents, R^2 close to 1, a band that holds the true curve and the points,
draw figures without overlapping text and list the failed points as skipped.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers.figures import overlapping_texts

from coupling import cli
from coupling.analysis import figures, fits
from coupling.analysis.fits import loglog_band
from coupling.sweep.analysis import analyze_sweep, is_sweep_dir
from coupling.sweep.spec import RESULT_COLUMNS, load_sweep, point_row, results_csv

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "sweeps"
XS = np.geomspace(0.5, 8.0, 8)
SLOPES = {40.0: 3.0, 60.0: 5.0}  # slope -> prefactor of the trigger time
P_TRIGGER, P_VELOCITY = -1.5, 0.5
NOISE = 1e-4
FAILED = {"diverged": "kinetic energy 12.5 above dem.max_kinetic_energy = 10 at step 345",
          "error": "RuntimeError: worker lost"}


def _make_sweep(d: Path, slopes: dict[float, float] = SLOPES) -> Path:
    """A sweep folder over (slope, alpha); one slope: only alpha varied."""
    rng = np.random.default_rng(7)
    keys = ["dem.slope_deg", "hydro.alpha"] if len(slopes) > 1 else ["hydro.alpha"]
    rows = []
    for slope, c in slopes.items():
        for x in XS:
            t = c * x**P_TRIGGER * (1 + NOISE * rng.standard_normal())
            v = 2.0 * x**P_VELOCITY * (1 + NOISE * rng.standard_normal())
            summary = {"status": "completed", "message": "completed 1000 steps",
                       "first_trigger_time": t, "triggered_fraction": 1.0,
                       "final_mean_velocity": [v, 0.0, 0.0], "wall_time": 1.0,
                       "exchanges": x - 3.0}  # a collect column with negative values
            values = {"dem.slope_deg": slope, "hydro.alpha": float(x)}
            rows.append(point_row(len(rows), {k: values[k] for k in keys}, summary,
                                  ["exchanges"]))
    for status, msg in FAILED.items():
        values = {"dem.slope_deg": 40.0, "hydro.alpha": 9.0}
        rows.append(point_row(len(rows), {k: values[k] for k in keys},
                              {"status": status, "message": msg}, ["exchanges"]))
    d.mkdir(parents=True)
    cols = ["point", *keys, *RESULT_COLUMNS, "exchanges"]
    (d / "results.csv").write_bytes(results_csv(rows, cols))
    (d / "sweep.toml").write_text('[sweep]\nscene = "simulation1"\n')
    (d / "points.json").write_text(json.dumps({"varied": keys}))
    return d


@pytest.fixture(scope="module")
def analysed(tmp_path_factory):
    """The synthetic sweep analysed once, with the overlapping texts of every figure drawn."""
    d = _make_sweep(tmp_path_factory.mktemp("sweep") / "sweep")
    overlaps: dict[str, list] = {}
    save = figures._save

    def checked(fig, path):
        overlaps[Path(path).name] = overlapping_texts(fig)
        return save(fig, path)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(figures, "_save", checked)
        paths = analyze_sweep(d)
    return d, paths, overlaps, json.loads((d / "analysis" / "analysis.json").read_text())


def _fits(doc: dict, quantity: str, parameter: str = "hydro.alpha") -> list[dict]:
    return [f for f in doc["fits"] if f["quantity"] == quantity and f["parameter"] == parameter]


def test_known_exponents_recovered_per_group(analysed):
    d, _, _, doc = analysed
    trig = _fits(doc, "first_trigger_time")
    assert sorted(f["group"]["dem.slope_deg"] for f in trig) == sorted(SLOPES)
    for f in trig:
        assert f["fitted"] and f["n"] == XS.size
        assert abs(f["exponent"] - P_TRIGGER) < 1e-3
        assert f["r2"] > 0.999
        assert f["prefactor"] == pytest.approx(SLOPES[f["group"]["dem.slope_deg"]], rel=1e-3)
    for q in ("final_mean_velocity_x", "final_mean_speed"):
        for f in _fits(doc, q):
            assert abs(f["exponent"] - P_VELOCITY) < 1e-3 and f["r2"] > 0.999
    report = (d / "analysis" / "report.md").read_text()
    assert "-1.5" in report and "first_trigger_time_vs_hydro_alpha.png" in report


def test_band_around_the_points(analysed):
    """The drawn band is narrow and every point lies within 4 noise deviations of it."""
    d, _, _, doc = analysed
    y_of = _trigger_times(d)
    tol = 4 * NOISE
    for f in _fits(doc, "first_trigger_time"):
        x = np.array(f["band95"]["x"])
        y = np.array([y_of[p] for p in f["points"]])
        lo, hi = np.array(f["band95"]["lower"]), np.array(f["band95"]["upper"])
        assert np.all(lo < hi) and np.all(hi / lo < 1 + 4 * tol)
        assert np.all(lo * (1 - tol) <= y) and np.all(y <= hi * (1 + tol))
        true = SLOPES[f["group"]["dem.slope_deg"]] * x**P_TRIGGER
        assert np.all(lo * (1 - tol) <= true) and np.all(true <= hi * (1 + tol))
        plo, phi = np.array(f["prediction95"]["lower"]), np.array(f["prediction95"]["upper"])
        assert np.all(plo < lo) and np.all(hi < phi)


def test_band_covers_the_true_line_95_percent_of_the_time():
    """Over many noisy samples of y = 3 x^-1.5 the 95 % confidence band holds the true value
    at a given x in about 95 % of them, the prediction band a new point as often."""
    rng = np.random.default_rng(11)
    x = np.geomspace(1.0, 10.0, 8)
    x0 = np.array([2.0, 9.0])
    n, inside, pred = 1000, np.zeros(2), np.zeros(2)
    for _ in range(n):
        y = 3.0 * x**-1.5 * 10 ** (0.05 * rng.standard_normal(x.size))
        line = fits.fit_power_law_xy(x, y)
        lo, hi = loglog_band(line, x0)
        true = 3.0 * x0**-1.5
        inside += (lo <= true) & (true <= hi)
        new = true * 10 ** (0.05 * rng.standard_normal(2))
        plo, phi = loglog_band(line, x0, prediction=True)
        pred += (plo <= new) & (new <= phi)
    assert np.all(np.abs(inside / n - 0.95) < 0.021)  # binomial sd: 0.007
    assert np.all(np.abs(pred / n - 0.95) < 0.021)


def _trigger_times(d: Path) -> dict[int, float]:
    """point -> first_trigger_time of the completed points, read back from results.csv."""
    from coupling.sweep.spec import read_results

    return {int(r["point"]): float(r["first_trigger_time"])
            for r in read_results(d / "results.csv") if r["status"] == "completed"}


def test_figures_drawn_without_overlapping_text(analysed):
    d, paths, overlaps, doc = analysed
    pngs = [p for p in paths if p.suffix == ".png"]
    assert (d / "analysis" / "first_trigger_time_vs_hydro_alpha.png") in pngs
    assert all(p.is_file() and p.stat().st_size > 0 for p in pngs)
    assert set(doc["figures"]) == {p.name for p in pngs} == set(overlaps)
    assert {k: v for k, v in overlaps.items() if v} == {}
    # the constant triggered fraction is not drawn; the negative column is drawn, not fitted
    assert "triggered_fraction_vs_hydro_alpha.png" not in doc["figures"]
    assert "exchanges_vs_hydro_alpha.png" in doc["figures"]
    assert not any(f["fitted"] for f in _fits(doc, "exchanges"))


def test_failed_points_listed_as_skipped(analysed):
    d, _, _, doc = analysed
    assert doc["points"] == 2 * XS.size + len(FAILED)
    assert doc["completed"] == 2 * XS.size
    assert {s["status"]: s["message"] for s in doc["skipped"]} == FAILED
    report = (d / "analysis" / "report.md").read_text()
    assert all(msg in report for msg in FAILED.values())


def test_cli_analyze_on_a_sweep_folder(tmp_path, capsys):
    d = _make_sweep(tmp_path / "sweep", {60.0: 5.0})
    assert is_sweep_dir(d)
    assert cli.main(["analyze", str(d)]) == 0
    assert (d / "analysis" / "report.md").is_file()
    assert "analysis.json" in capsys.readouterr().out
    doc = json.loads((d / "analysis" / "analysis.json").read_text())
    (f,) = _fits(doc, "first_trigger_time")
    assert f["group"] == {} and abs(f["exponent"] - P_TRIGGER) < 1e-3
    assert not is_sweep_dir(tmp_path)  # a run folder (or anything else) goes to analyze()


PAPER = {  # Sec. 3.3: the varied key and the fixed values each figure states
    "fig21.toml": ("dem.mu_dlow0", {"mu_d0": 1.4}),
    "fig22.toml": ("dem.gamma", {}),
    "fig23_k1.toml": ("dem.k1", {"k2": 0.002}),
    "fig23_k2.toml": ("dem.k2", {"k1": 0.004}),
}


@pytest.mark.parametrize("name", sorted(PAPER))
def test_figure_sweeps_vary_what_the_paper_varies(name):
    key, fixed = PAPER[name]
    spec = load_sweep(EXAMPLES / name)  # every point resolving: tests/test_examples.py
    assert spec.keys == [key]
    scenes = spec.resolve_points()
    name_ = key.split(".")[1]
    assert len({s.resolved["dem"][name_] for s in scenes}) == len(scenes) >= 5
    for s in scenes:
        assert s.mode == "coupled" and s.resolved["dem"]["steps"] == 10_000  # 10^4 steps
        assert all(s.resolved["dem"][k] == v for k, v in fixed.items())


def test_many_curves_fitted_one_by_one_not_pooled(tmp_path):
    """A grid whose other key has more values than are drawn (the open-choice sweeps: 81
    combinations) still gets one fit per curve: y = c_j x^p_j with its own exponent
    p_j = -0.3 - 0.1 j for each of 10 values of k_c, recovered to 1e-9 with R^2 = 1; a single
    power law through all 60 points (what the analysis did before) mixes them."""
    from coupling.sweep.analysis import MAX_GROUPS

    kcs = [10.0 + j for j in range(MAX_GROUPS + 2)]
    xs = np.geomspace(0.5, 1.0, 6)
    keys = ["dem.k_c", "hydro.alpha"]
    rows = []
    for j, kc in enumerate(kcs):
        for x in xs:
            t = (1.0 + j) * x ** (-0.3 - 0.1 * j)
            rows.append(point_row(len(rows), {"dem.k_c": kc, "hydro.alpha": float(x)},
                                  {"status": "completed", "message": "first trigger",
                                   "first_trigger_time": t, "triggered_fraction": 0.006,
                                   "final_mean_velocity": [0.0, 0.0, 0.0], "wall_time": 1.0},
                                  []))
    d = tmp_path / "sweep"
    d.mkdir()
    (d / "results.csv").write_bytes(results_csv(rows, ["point", *keys, *RESULT_COLUMNS]))
    (d / "sweep.toml").write_text('[sweep]\nscene = "simulation1"\n')
    (d / "points.json").write_text(json.dumps({"varied": keys}))
    analyze_sweep(d)
    doc = json.loads((d / "analysis" / "analysis.json").read_text())
    got = {f["group"]["dem.k_c"]: f for f in _fits(doc, "first_trigger_time")}
    assert sorted(got) == kcs
    for j, kc in enumerate(kcs):
        assert got[kc]["n"] == xs.size and got[kc]["r2"] > 1 - 1e-12
        assert abs(got[kc]["exponent"] - (-0.3 - 0.1 * j)) < 1e-9
    assert "first_trigger_time_vs_hydro_alpha.png" in doc["figures"]
    # a pooled fit of the same points: R^2 far from 1
    pooled = fits.fit_power_law_xy(np.tile(xs, len(kcs)),
                                   np.array([float(r["first_trigger_time"]) for r in rows]))
    assert pooled.r2 < 0.5
