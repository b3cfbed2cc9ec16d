"""Which texts of a drawn Matplotlib figure overlap (titles, labels, tick labels, legends)."""

from __future__ import annotations

import itertools

import matplotlib.text
import numpy as np


def _drawn_tick_labels(axis):
    out = []
    if not axis.get_visible():
        return out
    lo, hi = sorted(axis.get_view_interval())
    span = (hi - lo) * 1e-9
    for ticks, locs in ((axis.get_major_ticks(), axis.get_majorticklocs()),
                        (axis.get_minor_ticks(), axis.get_minorticklocs())):
        for tick, loc in zip(ticks, locs, strict=False):
            if lo - span <= loc <= hi + span:
                out += [t for t in (tick.label1, tick.label2) if t.get_visible()]
    return out


def drawn_texts(fig) -> list[matplotlib.text.Text]:
    """Every text the figure draws, tick labels only for ticks inside the view limits."""
    fig.canvas.draw()
    texts = []
    tick_labels = set()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            labels = _drawn_tick_labels(axis)
            tick_labels.update(id(t) for t in axis.get_ticklabels(which="both"))
            tick_labels.update(id(t) for tick in axis.get_major_ticks() + axis.get_minor_ticks()
                               for t in (tick.label1, tick.label2))
            texts += labels
    for t in fig.findobj(matplotlib.text.Text):
        if id(t) not in tick_labels:
            texts.append(t)
    return [t for t in texts if t.get_visible() and t.get_text().strip()]


def overlapping_texts(fig, pad: float = 0.0) -> list[tuple[str, str]]:
    """Pairs of drawn texts whose boxes overlap (by more than ``pad`` pixels)."""
    r = fig.canvas.get_renderer()
    boxes = []
    for t in drawn_texts(fig):
        bb = t.get_window_extent(r)
        if np.all(np.isfinite(bb.extents)) and bb.width > 0 and bb.height > 0:
            boxes.append((t.get_text(), bb.expanded(1.0, 1.0).padded(-pad)))
    return [(a, b) for (a, ba), (b, bb) in itertools.combinations(boxes, 2) if ba.overlaps(bb)]


def watch_saved_figures(monkeypatch) -> list[tuple[str, str, str]]:
    """Check every figure ``coupling.analysis.figures`` saves from now on: returns the list that
    collects ``(file name, text, text)`` for each overlapping pair (empty when none)."""
    from pathlib import Path

    from coupling.analysis import figures

    bad: list[tuple[str, str, str]] = []
    save = figures._save

    def check(fig, path):
        bad.extend((Path(path).name, a, b) for a, b in overlapping_texts(fig))
        return save(fig, path)

    monkeypatch.setattr(figures, "_save", check)
    return bad
