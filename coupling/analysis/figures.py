"""Matplotlib (Agg) figures of a run's analysis: one function per paper figure, each saves a PNG.

The functions take plain arrays and fit objects from :mod:`coupling.analysis.fits`; the selection
of data
(windows, snapshots) is done by :mod:`coupling.analysis.sections`. Quantities of the paper are
dimensionless ("we do not express the unit of measurement"), so axes say "model units".
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402

from coupling.analysis.fits import (  # noqa: E402
    GaussianFit,
    LineFit,
    PowerLawLSQ,
    PowerLawML,
    log_histogram,
    loglog_band,
)
from coupling.io import rundir  # noqa: E402
from coupling.io.grids import read_asc  # noqa: E402

log = logging.getLogger(__name__)

REST, MOBILE = "tab:red", "tab:green"
LARGE, SMALL = "tab:blue", "tab:green"
TIME_LABEL = "time t [model units]"
DPI = 110  # resolution of every PNG


def _save(fig: plt.Figure, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    rundir.note_written(path)
    log.info("wrote %s", path)
    return path


def _marker_size(n: int) -> float:
    return float(np.clip(3000.0 / max(n, 1), 1.0, 30.0))


#: the names of the particle coordinates: in the plane frame of a slope (Simulations 1, 2),
#: and in the map frame of a run on a terrain ([terrain]: x east, y north, z the elevation)
AXES = {
    "slope": ("x (down slope)", "y (across slope)", "z (normal to slope)"),
    "terrain": ("x (east)", "y (north)", "z (elevation)"),
}


def axis_label(frame: str, i: int) -> str:
    """The label of coordinate ``i`` (0, 1, 2) in ``frame`` ("slope" or "terrain")."""
    return f"{AXES[frame][i]} [model units]"


def configurations(
    snaps: Sequence[tuple[float, np.ndarray, np.ndarray]], path: Path, title: str = "",
    frame: str = "slope",
) -> Path:
    """Configurations at rest (red) / mobile (green) at several times (Figs. 7, 13).

    ``snaps`` holds (time, points (N, 3), mobile (N,) bool). Top row: side view, x along the slope
    vs z normal to it; bottom row: top view, x vs y. On a terrain (``frame="terrain"``) the
    same coordinates are the map's: x east, y north, z the elevation.
    """
    k = len(snaps)
    fig, axes = plt.subplots(2, k, figsize=(4.0 * k, 6.5), squeeze=False)
    allp = np.concatenate([p for _, p, _ in snaps])
    xlim = (allp[:, 0].min() - 1, allp[:, 0].max() + 1)
    lims = {
        2: (allp[:, 2].min() - 0.5, allp[:, 2].max() + 0.5),
        1: (allp[:, 1].min() - 0.5, allp[:, 1].max() + 0.5),
    }
    for j, (t, p, mob) in enumerate(snaps):
        s = _marker_size(len(p))
        for row, c in enumerate((2, 1)):
            ax = axes[row, j]
            ax.scatter(p[~mob, 0], p[~mob, c], s=s, c=REST, label=f"at rest ({(~mob).sum()})")
            ax.scatter(p[mob, 0], p[mob, c], s=s, c=MOBILE, label=f"mobile ({mob.sum()})")
            ax.set_xlim(*xlim)
            ax.set_ylim(*lims[c])
            ax.set_xlabel(axis_label(frame, 0))
            ax.set_ylabel(axis_label(frame, c))
            if row == 0:
                ax.set_title(f"t = {t:.4g}")
            ax.legend(loc="upper right", fontsize=7, markerscale=2)
    fig.suptitle(title or "configurations: red at rest, green mobile")
    fig.tight_layout()  # long tick labels (map coordinates) must not push a label into a legend
    return _save(fig, path)


def world_frame(points: np.ndarray, mobile: np.ndarray, phi: float, path: Path, t: float,
                fall_line: np.ndarray | None = None) -> Path:
    """Final configuration rotated into the real (horizontal, vertical) frame of a slope phi.

    The right-bottom panel of Figs. 7 and 13: the plane frame (x down slope, z normal) is rotated
    by the slope angle so the base is drawn inclined as it is in reality. On a terrain the
    points are already in the real frame: with ``fall_line`` (the terrain's mean down-slope
    unit vector) the figure shows the distance along its horizontal direction against the
    elevation, unrotated (``phi`` is then the mean slope, for the title).
    """
    fig, ax = plt.subplots(figsize=(7, 5))
    if fall_line is None:
        x, z = points[:, 0], points[:, 2]
        X = x * np.cos(phi) + z * np.sin(phi)
        Z = -x * np.sin(phi) + z * np.cos(phi)
        xb = np.array([min(0.0, x.min()), x.max() + 2])
        ax.plot(xb * np.cos(phi), -xb * np.sin(phi), "k-", lw=1, label="base of the slope")
        where = f"slope {np.degrees(phi):.1f} deg"
    else:
        h = np.asarray(fall_line, dtype=float)[:2]
        h = h / np.linalg.norm(h)
        X, Z = points[:, :2] @ h, points[:, 2]
        where = f"along the terrain's mean fall line, mean slope {np.degrees(phi):.1f} deg"
    s = _marker_size(len(X))
    ax.scatter(X[~mobile], Z[~mobile], s=s, c=REST, label="at rest")
    ax.scatter(X[mobile], Z[mobile], s=s, c=MOBILE, label="mobile")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("horizontal distance" + (" down the fall line" if fall_line is not None
                                            else "") + " [model units]")
    ax.set_ylabel("elevation [model units]")
    ax.set_title(f"configuration at t = {t:.4g} in the real frame ({where})")
    ax.legend(fontsize=8)
    return _save(fig, path)


def _pl_label(
    prefix: str, lsq: PowerLawLSQ | None, ml: PowerLawML | None, scale: float = 1.0
) -> tuple[str, str]:
    a = b = ""
    if lsq is not None:
        a = (
            f"{prefix} least squares: alpha = {lsq.alpha:.2f} +- {lsq.alpha_err:.2f}, "
            f"R^2 = {lsq.r2:.4f}"
        )
    if ml is not None:
        b = (
            f"{prefix} max. likelihood: alpha = {ml.alpha:.2f} +- {ml.alpha_err:.2f}, "
            f"xmin = {ml.xmin * scale:.3g}, KS = {ml.ks:.3f}"
        )
    return a, b


def power_law_distribution(
    data: np.ndarray,
    lsq: PowerLawLSQ | None,
    ml: PowerLawML | None,
    path: Path,
    xlabel: str,
    title: str,
    bins: int | None = None,
    ml_scale: float = 1.0,
) -> Path:
    """Log-log histogram (pdf) and CCDF of ``data`` with the least-squares and ML power laws.

    Figs. 8, 15 (trigger intervals) and the bottom panels of Figs. 10, 17. ``ml_scale`` converts
    the ML fit's ``xmin`` to data units when it was fitted on lattice units.
    """
    x = np.asarray(data, dtype=float)
    x = x[np.isfinite(x) & (x > 0)]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.3))
    la, lb = _pl_label("", lsq, ml, ml_scale)
    c, dens, counts, _ = log_histogram(x, bins=bins)
    keep = counts > 0
    a1.loglog(c[keep], dens[keep], "o", color="tab:blue", label=f"histogram (n = {x.size})")
    if lsq is not None:
        xx = np.geomspace(lsq.line.x.min(), lsq.line.x.max(), 50)
        a1.loglog(xx, lsq.line(xx), "k-", label=la)
    if ml is not None:
        xmin = ml.xmin * ml_scale
        xx = np.geomspace(xmin, x.max(), 50)
        frac = ml.n_tail / max(x.size, 1)
        pdf = frac * (ml.alpha - 1) / xmin * (xx / xmin) ** (-ml.alpha)
        a1.loglog(xx, pdf, "r--", label=lb)
    a1.set_xlabel(xlabel)
    a1.set_ylabel("probability density")
    a1.legend(fontsize=7)
    xs = np.sort(x)
    ccdf = 1.0 - np.arange(xs.size) / xs.size
    uniq, first = np.unique(xs, return_index=True)  # one point per distinct value (ties)
    a2.loglog(uniq, ccdf[first], ".", ms=4, color="tab:blue", label="empirical P(X >= x)")
    if ml is not None:
        xmin = ml.xmin * ml_scale
        xx = np.geomspace(xmin, xs.max(), 50)
        frac = ml.n_tail / max(x.size, 1)
        a2.loglog(
            xx, frac * (xx / xmin) ** (1 - ml.alpha), "r--", label=f"ML: slope {1 - ml.alpha:.2f}"
        )
    a2.set_xlabel(xlabel)
    a2.set_ylabel("complementary CDF")
    a2.legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


def kinetic_energy(
    t: np.ndarray,
    ke: np.ndarray,
    t_inc: np.ndarray,
    dke: np.ndarray,
    path: Path,
    marks: dict[str, float] | None = None,
) -> Path:
    """Mean kinetic energy (red) and its increments (blue, rescaled) vs time (Figs. 9, 16)."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    a1.plot(t, ke, "r-", lw=1.2, label="mean kinetic energy")
    if dke.size and np.nanmax(np.abs(dke)) > 0:
        scale = np.nanmax(np.abs(ke)) / np.nanmax(np.abs(dke))
        a1.plot(t_inc, dke * scale, "b-", lw=0.6, label=f"increments x {scale:.3g} (display)")
    a1.set_ylabel("mean kinetic energy [model units]")
    pos = ke > 0
    if pos.any():
        a2.semilogy(t[pos], ke[pos], "r-", lw=1.2, label="mean kinetic energy")
    if dke.size:
        p = dke > 0
        a2.semilogy(t_inc[p], dke[p], "b.", ms=2, label="positive increments")
    a2.set_xlabel(TIME_LABEL)
    a2.set_ylabel("log scale [model units]")
    # the window marks are named in the legend, not by text at the lines: marks close in time
    # would print their names on top of each other
    styles = [(":", "0.35"), ("--", "0.55"), ("-.", "0.45"), ((0, (1, 3)), "0.25")]
    shown = [(n, tv) for n, tv in (marks or {}).items() if tv is not None and np.isfinite(tv)]
    for i, (name, tv) in enumerate(shown):
        ls, color = styles[i % len(styles)]
        for ax in (a1, a2):
            ax.axvline(tv, ls=ls, lw=0.9, color=color,
                       label=f"{name} (t = {tv:.3g})" if ax is a1 else None)
    a1.legend(fontsize=8)
    a2.legend(fontsize=8)
    return _save(fig, path)


def increments_transition(
    early: np.ndarray | None,
    gauss: GaussianFit | None,
    late: np.ndarray | None,
    lsq: PowerLawLSQ | None,
    ml: PowerLawML | None,
    path: Path,
    early_label: str,
    late_label: str,
    bins: int | None = None,
) -> Path:
    """Gaussian (early window, top) -> power law (to the end of triggering), Figs. 10, 17."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 8))
    if early is not None and gauss is not None:
        w = np.diff(gauss.centres).mean() if gauss.centres.size > 1 else 1.0
        a1.bar(
            gauss.centres,
            gauss.density,
            width=w,
            color="tab:blue",
            alpha=0.6,
            label=f"increments, {early_label} (n = {gauss.n})",
        )
        xx = np.linspace(gauss.centres.min() - w, gauss.centres.max() + w, 200)
        a1.plot(
            xx,
            gauss.pdf(xx),
            "k-",
            label=f"Gaussian: mu = {gauss.mu:.3g}, sigma = {gauss.sigma:.3g}, R^2 = {gauss.r2:.4f}",
        )
        a1.legend(fontsize=7)
    else:
        a1.text(
            0.5, 0.5, "too few increments in the early window", ha="center", transform=a1.transAxes
        )
    a1.set_xlabel("mean kinetic energy increment dE [model units]")
    a1.set_ylabel("probability density")
    if late is not None and (lsq is not None or ml is not None):
        x = late[np.isfinite(late) & (late > 0)]
        c, dens, counts, _ = log_histogram(x, bins=bins)
        k = counts > 0
        a2.loglog(c[k], dens[k], "o", color="tab:blue", label=f"|dE|, {late_label} (n = {x.size})")
        la, lb = _pl_label("", lsq, ml)
        if lsq is not None:
            xx = np.geomspace(lsq.line.x.min(), lsq.line.x.max(), 50)
            a2.loglog(xx, lsq.line(xx), "k-", label=la)
        if ml is not None:
            xx = np.geomspace(ml.xmin, x.max(), 50)
            frac = ml.n_tail / max(x.size, 1)
            a2.loglog(
                xx, frac * (ml.alpha - 1) / ml.xmin * (xx / ml.xmin) ** (-ml.alpha), "r--", label=lb
            )
        a2.legend(fontsize=7)
    else:
        a2.text(
            0.5, 0.5, "too few increments to fit a power law", ha="center", transform=a2.transAxes
        )
    a2.set_xlabel("|mean kinetic energy increment| [model units]")
    a2.set_ylabel("probability density")
    return _save(fig, path)


def mean_velocity(
    t: np.ndarray,
    vx: np.ndarray,
    t_model: np.ndarray,
    v_model: np.ndarray,
    path: Path,
    label: str,
    t_fail: float,
    extra: Sequence[tuple[np.ndarray, np.ndarray, str, str]] = (),
) -> Path:
    """Mean velocity along the slope (green) vs the effective 1D model of eq. 19 (Figs. 11, 18);
    ``extra``: more curves as (t, v, matplotlib format, label)."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(t, vx, "g-", lw=1.5, label="simulation: mean v_x over all particles")
    ax.plot(t_model, v_model, "k--", lw=1.5, label=label)
    for tt, vv, fmt, lab in extra:
        ax.plot(tt, vv, fmt, lw=1.2, label=lab)
    ax.axvline(t_fail, ls=":", color="gray", lw=0.8, label=f"failure instant t0 = {t_fail:.4g}")
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel("mean velocity along the slope [model units]")
    ax.legend(fontsize=8)
    return _save(fig, path)


def velocity_components(
    panels: Sequence[tuple[str, str, np.ndarray, GaussianFit | None]], path: Path, ncols: int = 3
) -> Path:
    """Histograms of v_x, v_y, v_z of mobile particles with Gaussian fits, early and late times.

    ``panels`` holds (row label, component name, values, fit); log y shows the tails, where a
    Gaussian is a parabola.
    """
    nrows = max(1, int(np.ceil(len(panels) / ncols)))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.6 * nrows), squeeze=False)
    for ax in axes.ravel()[len(panels) :]:
        ax.set_visible(False)
    for ax, (row, comp, v, g) in zip(axes.ravel(), panels, strict=False):
        v = v[np.isfinite(v)]
        if g is not None:
            w = np.diff(g.centres).mean() if g.centres.size > 1 else 1.0
            k = g.density > 0
            ax.semilogy(g.centres[k], g.density[k], "o", ms=3, label=f"{comp} (n = {v.size})")
            xx = np.linspace(g.centres.min() - w, g.centres.max() + w, 200)
            ax.semilogy(
                xx, g.pdf(xx), "k-", label=f"Gauss mu={g.mu:.2g} sd={g.sigma:.2g} R^2={g.r2:.3f}"
            )
            ax.set_ylim(bottom=max(g.density[k].min() / 5, 1e-12) if k.any() else None)
            ax.legend(fontsize=6)
        else:
            ax.text(
                0.5,
                0.5,
                f"too few mobile particles ({v.size})",
                ha="center",
                transform=ax.transAxes,
            )
        ax.set_title(f"{comp}, {row}", fontsize=9)
        ax.set_xlabel(f"{comp} [model units]")
        ax.set_ylabel("probability density")
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(5))  # room for "-0.075"
    fig.tight_layout()
    return _save(fig, path)


def segregation(
    points: np.ndarray,
    large: np.ndarray,
    edges: np.ndarray,
    counts: np.ndarray,
    fit: LineFit | None,
    path: Path,
    selected: np.ndarray | None = None,
    totals: np.ndarray | None = None,
    frame: str = "slope",
) -> Path:
    """Final configuration, large (blue) / small (green), and large counts per layer (Fig. 14)."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 8))
    s = _marker_size(len(points))
    sel = np.ones(len(points), bool) if selected is None else np.asarray(selected, bool)
    if (~sel).any():
        lab = f"never moved ({(~sel).sum()}, not counted)"
        a1.scatter(points[~sel, 0], points[~sel, 2], s=s, c="lightgray", label=lab)
    sm, lg = sel & ~large, sel & large
    a1.scatter(points[sm, 0], points[sm, 2], s=s, c=SMALL, label=f"small ({sm.sum()})")
    a1.scatter(points[lg, 0], points[lg, 2], s=s, c=LARGE, label=f"large ({lg.sum()})")
    for e in edges:
        a1.axhline(e, color="gray", lw=0.6, ls=":")
    a1.set_xlabel(axis_label(frame, 0))
    a1.set_ylabel(axis_label(frame, 2))
    a1.set_title("final configuration, layers dotted")
    a1.legend(fontsize=8)
    idx = np.arange(1, len(counts) + 1)
    k = counts > 0
    a2.loglog(idx[k], counts[k], "bs", label="large particles per layer")
    if fit is not None:
        xx = np.geomspace(1, len(counts), 50)
        a2.loglog(
            xx, fit(xx), "k-", label=f"least squares: N ~ k^{fit.slope:.2f}, R^2 = {fit.r2:.4f}"
        )
    a2.set_xticks(idx, [str(i) for i in idx])
    a2.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    a2.set_xlabel("layer index k (1 = bottom)")
    a2.set_ylabel("number of large particles")
    a2.legend(fontsize=8, loc="upper left")
    if totals is not None:
        tot = np.asarray(totals, dtype=float)
        frac = np.divide(counts, tot, out=np.full(tot.shape, np.nan), where=tot > 0)
        a3 = a2.twinx()
        a3.plot(idx, frac, "o--", color="tab:orange", label="large fraction of the layer")
        a3.set_ylabel("large fraction", color="tab:orange")
        a3.set_ylim(0, max(1.2 * np.nanmax(frac), 0.05) if np.isfinite(frac).any() else 1)
        a3.legend(fontsize=8, loc="center right")
    return _save(fig, path)


def factor_of_safety(xy: np.ndarray, t_fail: np.ndarray, t_trig: np.ndarray | None,
                     z: np.ndarray, t: np.ndarray, fs_col: np.ndarray, picks: Sequence[int],
                     col_label: str, path: Path, frame: str = "slope") -> Path:
    """Left: the time at which each column's factor of safety first drops below 1, over (x, y)
    (grey: never); middle: the particles' first trigger per column against it; right: FS(z) of
    one column at a few times (coupling.run.safety, eqs. 7-9 at rest)."""
    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(15, 4.6))
    fails = np.isfinite(t_fail)
    if (~fails).any():
        a1.scatter(xy[~fails, 0], xy[~fails, 1], c="lightgray", marker="s", s=30,
                   label="never below 1")
    if fails.any():
        sc = a1.scatter(xy[fails, 0], xy[fails, 1], c=t_fail[fails], cmap="viridis_r",
                        marker="s", s=30)
        fig.colorbar(sc, ax=a1, label="first FS < 1 [model units]")
    a1.set_xlabel(axis_label(frame, 0))
    a1.set_ylabel(axis_label(frame, 1))
    a1.set_title("time of FS < 1 per column")
    a1.set_aspect("equal", adjustable="datalim")
    if (~fails).any():
        a1.legend(fontsize=7, loc="upper right")
    if t_trig is not None:
        ok = np.isfinite(t_trig) & fails
        a2.plot(t_fail[ok], t_trig[ok], "b.", ms=4, label=f"columns ({ok.sum()})")
        if ok.any():
            lo = float(min(t_fail[ok].min(), t_trig[ok].min()))
            hi = float(max(t_fail[ok].max(), t_trig[ok].max()))
            a2.plot([lo, hi], [lo, hi], "k--", lw=0.8, label="equal")
        a2.legend(fontsize=8)
    a2.set_xlabel("first FS < 1 [model units]")
    a2.set_ylabel("first particle trigger in the column")
    a2.set_title("factor of safety against the particles")
    for i in picks:
        a3.plot(fs_col[i], z, lw=1.2, label=f"t = {t[i]:.3g}")
    a3.axvline(1.0, color="k", ls=":", lw=0.8)
    a3.invert_yaxis()
    a3.set_xscale("log")
    a3.set_xlabel("factor of safety FS")
    a3.set_ylabel("depth z [model units]")
    a3.set_title(f"FS(z), {col_label}")
    a3.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def water_content(z: np.ndarray, t: np.ndarray, theta_col: np.ndarray, picks: Sequence[int],
                  col_label: str, path: Path) -> Path:
    """Water content of one column (Figs. 6, 12): left, theta(z) at successive times (one curve
    each, later times further right); right, theta over depth and time as a map."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.8))
    cmap = plt.get_cmap("Blues")
    for n, i in enumerate(picks):
        a1.plot(theta_col[i], z, color=cmap(0.3 + 0.7 * n / max(len(picks) - 1, 1)), lw=1.2,
                label=f"t = {t[i]:.3g}")
    a1.invert_yaxis()
    a1.set_xlabel("water content theta")
    a1.set_ylabel("depth z [model units]")
    a1.set_title(f"theta(z) at successive times, {col_label}")
    a1.legend(fontsize=7, ncol=2)
    im = a2.pcolormesh(t, z, theta_col.T, shading="auto", cmap="Blues")
    a2.invert_yaxis()
    fig.colorbar(im, ax=a2, label="theta")
    a2.set_xlabel(TIME_LABEL)
    a2.set_ylabel("depth z [model units]")
    a2.set_title("theta over depth and time")
    fig.tight_layout()
    return _save(fig, path)


# ------------------------------------------------------------------------------------------
# sweeps (Figs. 19-23): a result against a varied key, one curve per group, power-law fits
# ------------------------------------------------------------------------------------------
def _tick_value(v: float, _pos: int | None = None) -> str:
    return f"{v:.3g}"


def _log_ticks(axis, lo: float, hi: float) -> None:
    """Readable, non-overlapping tick labels of a log axis spanning [lo, hi] (lo > 0)."""
    decades = float(np.log10(hi / lo)) if hi > lo else 0.0
    if decades < 1.0:  # less than a decade: a few plain values
        cand = [t for t in matplotlib.ticker.MaxNLocator(7, steps=[1, 2, 5, 10]).tick_values(lo, hi)
                if lo * (1 - 1e-9) <= t <= hi * (1 + 1e-9) and t > 0]
        ticks: list[float] = []
        gap = max(float(np.log10(hi / lo)), 1e-12) / 6.0  # spaced on the log axis
        for t in cand:
            if not ticks or np.log10(t / ticks[-1]) >= gap:
                ticks.append(float(t))
        if len(ticks) < 2:
            ticks = [lo, hi]
        axis.set_major_locator(matplotlib.ticker.FixedLocator(ticks))
    else:
        subs = (1.0, 2.0, 5.0) if decades <= 3.0 else (1.0,)
        axis.set_major_locator(matplotlib.ticker.LogLocator(base=10.0, subs=subs, numticks=8))
    axis.set_major_formatter(matplotlib.ticker.FuncFormatter(_tick_value))
    axis.set_minor_formatter(matplotlib.ticker.NullFormatter())


def sweep_curves(curves: Sequence, path: Path, x_label: str, y_label: str,
                 title: str = "") -> Path:
    """A sweep result against a varied key (Figs. 19-23): one marker colour per curve.

    ``curves`` are :class:`coupling.sweep.analysis.Curve` objects (``label``, ``x``, ``y`` and
    the log-log ``line`` or ``None``). Log-log axes when every value is positive; each fitted
    curve gets its power law ``y = c x^p`` (dashed) with the 95 % confidence band of the fit
    (shaded) and ``p`` and R^2 in the legend, placed beside the axes.
    """

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    allx = np.concatenate([np.asarray(c.x, dtype=float) for c in curves])
    ally = np.concatenate([np.asarray(c.y, dtype=float) for c in curves])
    log_x, log_y = bool(np.all(allx > 0)), bool(np.all(ally > 0))
    loglog = log_x and log_y
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    ylo, yhi = float(ally.min()), float(ally.max())
    for i, c in enumerate(curves):
        col = colours[i % len(colours)]
        label = c.label
        if c.line is not None:
            label += f": p = {c.line.slope:.3g}, R² = {c.line.r2:.4f}"
        ax.plot(c.x, c.y, "o", color=col, ms=5, label=label)
        if c.line is not None:
            xs = np.geomspace(float(np.min(c.x)), float(np.max(c.x)), 100)
            lo, hi = loglog_band(c.line, xs)
            if np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)):
                ax.fill_between(xs, lo, hi, color=col, alpha=0.2, lw=0)
                ylo, yhi = min(ylo, float(lo.min())), max(yhi, float(hi.max()))
            ax.plot(xs, c.line(xs), "--", color=col, lw=1.2)
    if loglog:
        ax.set_xscale("log")
        ax.set_yscale("log")
        _log_ticks(ax.xaxis, float(allx.min()), float(allx.max()))
        _log_ticks(ax.yaxis, ylo, yhi)
    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    ax.set_title(title or f"{y_label} vs {x_label}", fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, borderaxespad=0.0)
    ax.grid(True, which="major", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


# ------------------------------------------------------------------------------------------
# terrain (issue 14)
# ------------------------------------------------------------------------------------------
def hillshade(z: np.ndarray, cellsize: float, azdeg: float = 315.0, altdeg: float = 45.0
              ) -> np.ndarray:
    """Hillshade in [0, 1] of heights ``z`` (ny, nx; row 0 = south, NaN = NODATA -> NaN) lit
    from ``azdeg`` (clockwise from north) at ``altdeg`` above the horizon
    (``matplotlib.colors.LightSource``)."""
    from matplotlib.colors import LightSource

    z = np.asarray(z, dtype=float)
    nodata = np.isnan(z)
    filled = np.where(nodata, np.nanmean(z) if (~nodata).any() else 0.0, z)
    # LightSource takes row 0 as north: flip in and out
    hs = LightSource(azdeg=azdeg, altdeg=altdeg).hillshade(filled[::-1], dx=cellsize,
                                                           dy=cellsize)[::-1]
    return np.where(nodata, np.nan, hs)


def runout_maps(z: np.ndarray, x0: float, y0: float, cellsize: float,
                maps: dict[str, tuple[np.ndarray, str, str]], path: Path, title: str = "",
                length_label: str = "model units") -> Path:
    """Runout maps over the hillshade of the terrain: one panel per entry of ``maps``
    (name -> (values (ny, nx) with NaN or 0 = none, panel title, colour-bar label)); the
    cells without a value show the bare hillshade, NODATA cells are white."""
    z = np.asarray(z, dtype=float)
    ny, nx = z.shape
    ext = (x0 - 0.5 * cellsize, x0 + (nx - 0.5) * cellsize, y0 - 0.5 * cellsize,
           y0 + (ny - 0.5) * cellsize)
    hs = hillshade(z, cellsize)
    n = len(maps)
    cols = 2 if n > 1 else 1
    rows = (n + cols - 1) // cols
    aspect = (ext[3] - ext[2]) / max(ext[1] - ext[0], 1e-12)
    fig, axes = plt.subplots(rows, cols, figsize=(6.2 * cols, max(2.6, 5.0 * aspect) * rows + 0.6),
                             squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    for ax, (name, (v, label, unit)) in zip(axes.ravel(), maps.items(), strict=False):
        # a soft grey (the shade never black) so the maps on top stay readable
        ax.imshow(hs, origin="lower", extent=ext, cmap="gray", vmin=-0.6, vmax=1.1,
                  interpolation="bilinear")
        v = np.asarray(v, dtype=float)
        empty = ~np.isfinite(v) | ((v <= 0) & (name != "arrival_time"))  # (a time 0 is a value)
        shown = np.ma.masked_where(empty, v)
        if shown.count():
            im = ax.imshow(shown, origin="lower", extent=ext, cmap="viridis" if name !=
                           "arrival_time" else "plasma_r", alpha=0.75, interpolation="nearest")
            fig.colorbar(im, ax=ax, label=unit, shrink=0.85)
        else:
            ax.text(0.5, 0.5, "no particle here", transform=ax.transAxes, ha="center")
        ax.set_title(label)
        ax.set_xlabel(f"x [{length_label}]")
        ax.set_ylabel(f"y [{length_label}]")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def runout_chain(out_dir: Path, elevation: np.ndarray, grid) -> Path:
    """``DIR/runout.png`` of a runout chain (``rainslide trigrs --runout``): the factor of
    safety at the time each cell fails (the last output time's where it never does) beside
    the final deposit thickness, both over the terrain's hillshade in map coordinates
    (metres), the released cells outlined (FS = 1)."""
    out = Path(out_dir)
    t_fail = read_asc(out / "maps" / "time_of_failure.asc").values
    ks = sorted(int(p.stem.rsplit("_", 1)[1]) for p in (out / "maps").glob("fs_min_*.asc"))
    fs = read_asc(out / "maps" / f"fs_min_{ks[-1]}.asc").values
    times = json_times(out)
    for k in ks:  # FS at the failure time of each failed cell
        at = t_fail == times[k - 1]
        fs = np.where(at, read_asc(out / "maps" / f"fs_min_{k}.asc").values, fs)
    dep = read_asc(out / "runout" / "final_thickness.asc").values
    released = read_asc(out / "released.asc").values > 0
    c = grid.cellsize
    ext = (grid.xll, grid.xll + grid.ncols * c, grid.yll, grid.yll + grid.nrows * c)
    hs = hillshade(elevation, c)
    aspect = grid.nrows / max(grid.ncols, 1)
    fig, axes = plt.subplots(1, 2, figsize=(12.4, max(3.0, 5.4 * aspect) + 0.8))
    for ax in axes:
        ax.imshow(hs, origin="lower", extent=ext, cmap="gray", vmin=-0.6, vmax=1.1,
                  interpolation="bilinear")
        ax.contour(np.linspace(ext[0] + c / 2, ext[1] - c / 2, grid.ncols),
                   np.linspace(ext[2] + c / 2, ext[3] - c / 2, grid.nrows),
                   released.astype(float), levels=[0.5], colors="k", linewidths=1.2)
        ax.set_xlabel("easting [m]")
        ax.set_ylabel("northing [m]")
        ax.ticklabel_format(useOffset=False, style="plain")
    im = axes[0].imshow(np.ma.masked_invalid(fs), origin="lower", extent=ext, cmap="RdYlGn",
                        vmin=0.5, vmax=1.5, alpha=0.8, interpolation="nearest")
    fig.colorbar(im, ax=axes[0], label="factor of safety", shrink=0.85)
    axes[0].set_title("infinite-slope FS at failure (outline: released cells)")
    shown = np.ma.masked_where(~np.isfinite(dep) | (dep <= 0), dep)
    if shown.count():
        im = axes[1].imshow(shown, origin="lower", extent=ext, cmap="viridis", alpha=0.8,
                            interpolation="nearest")
        fig.colorbar(im, ax=axes[1], label="deposit thickness [m] (bulk soil)", shrink=0.85)
    axes[1].set_title("final deposit")
    fig.tight_layout()
    return _save(fig, out / "runout.png")


def json_times(out: Path) -> list[float]:
    """The output times [s] of a TRIGRS run directory's summary.json."""
    return [float(t) for t in json.loads((Path(out) / "summary.json").read_text())[
        "output_times"]]
