"""What every figure the tool writes must show, checked on the drawn figure (issue 25, item 10).

Written down for a reader, then checked where a machine can:

* a title that says what is drawn (a map names its metric) and axis labels with units (the
  labels come from :data:`mfsmc_jax.plotting.common.LABELS`; tests/test_plots.py checks them);
* no legend over a title (the figure's or a panel's): their bounding boxes do not overlap;
* no legend over the data: no vertex of a panel's lines lies inside a legend's box;
* readable: written at :data:`MIN_DPI` dots per inch or more, no text under :data:`MIN_FONT_PT`;
* every control law distinguishable without its colour: the lines of a panel labelled with a law
  differ in dash pattern or marker.

:func:`problems` lists what a figure breaks; :func:`reviewing` checks every figure saved while it
is active (``Figure.savefig`` wrapped), so a command run in-process has each of its figures read.
"""

from __future__ import annotations

import contextlib

import numpy as np
from matplotlib.figure import Figure
from matplotlib.text import Text

from mfsmc_jax.controllers import LAWS

MIN_DPI = 100
MIN_FONT_PT = 8.0


def _law(label: str) -> str | None:
    return next((law for law in sorted(LAWS, key=len, reverse=True) if label.startswith(law)), None)


def problems(fig: Figure, dpi: float | None = None) -> list[str]:
    """What ``fig`` (saved at ``dpi``) breaks of the rules above; empty when none."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()  # pyright: ignore[reportAttributeAccessIssue]
    found = []
    if dpi is not None and dpi < MIN_DPI:
        found.append(f"written at {dpi:g} dpi (< {MIN_DPI})")
    titles = [t for t in [fig._suptitle] + [ax.title for ax in fig.axes] if t is not None]
    titles = [t for t in titles if t.get_visible() and t.get_text().strip()]
    legends = [(lg, None) for lg in fig.legends] + [
        (ax.get_legend(), ax) for ax in fig.axes if ax.get_legend()
    ]
    for lg, ax in legends:
        box = lg.get_window_extent(r)
        for t in titles:
            if box.overlaps(t.get_window_extent(r)):
                found.append(f"legend over the title {t.get_text()!r}")
        for panel in [ax] if ax is not None else fig.axes:
            for line in panel.get_lines():
                xy = line.get_xydata()
                if not len(xy):
                    continue
                px = line.get_transform().transform(np.asarray(xy, dtype=float))
                inside = (px[:, 0] > box.x0) & (px[:, 0] < box.x1) & (px[:, 1] > box.y0) & (px[:, 1] < box.y1)
                if inside.any():
                    found.append(
                        f"legend over the data of line {line.get_label()!r} ({int(inside.sum())} points)"
                    )
                    break
    for t in fig.findobj(Text):
        if t.get_visible() and t.get_text().strip() and t.get_fontsize() < MIN_FONT_PT:
            found.append(f"text {t.get_text()[:30]!r} at {t.get_fontsize():g} pt (< {MIN_FONT_PT:g})")
    for ax in fig.axes:
        looks: dict[tuple, str] = {}
        for line in ax.get_lines():
            law = _law(str(line.get_label()))
            if law is None:
                continue
            look = (str(line.get_linestyle()), str(line.get_marker()))
            if look in looks and looks[look] != law:
                found.append(f"{law} and {looks[look]} drawn alike ({look}) in panel {ax.get_title()!r}")
            looks.setdefault(look, law)
    return found


@contextlib.contextmanager
def reviewing(monkeypatch):
    """Check every figure saved inside the block; yields the list of ``(file, problems)``."""
    seen: list[tuple[str, list[str]]] = []
    original = Figure.savefig

    def savefig(self, fname, *args, **kwargs):
        original(self, fname, *args, **kwargs)
        dpi = kwargs.get("dpi")
        seen.append((str(fname), problems(self, dpi if isinstance(dpi, (int, float)) else self.dpi)))

    monkeypatch.setattr(Figure, "savefig", savefig)
    yield seen
