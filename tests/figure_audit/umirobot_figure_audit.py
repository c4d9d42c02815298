"""A matplotlib backend for the lecture runs: Jupyter's inline backend, with every shown figure audited.

The lectures' figures are read by students on laptops; issue 28 found a frame
label drawn over another and a 7 pt legend. ``tests/conftest.py`` sets
``MPLBACKEND=module://umirobot_figure_audit`` (and this folder on
``PYTHONPATH``) for the notebook kernels nbmake starts, so ``plt.show()`` in a
lecture draws the figure, checks it, displays it as the inline backend does,
and raises :class:`FigureAuditError` (the cell fails, naming the figure and
the text) when

* a text is smaller than :data:`MIN_FONT_PT` (legend entries, titles, labels,
  annotations, tick labels), or
* two texts of one axes (``ax.text`` / ``ax.annotate``, in 2-D or 3-D) overlap
  on the drawn figure by more than :data:`MAX_OVERLAP` of the smaller one, or
* a legend covers a text outside it (a title, an axis or tick label, a label).

Only ``plt.show()`` is audited: every lecture cell that draws a figure ends
with it (``tests/test_lectures.py`` checks that).
"""
from __future__ import annotations

import matplotlib.text
from matplotlib._pylab_helpers import Gcf
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib_inline import backend_inline as _inline
from matplotlib_inline.backend_inline import (  # noqa: F401 - the backend API matplotlib looks up
    FigureCanvas,
    flush_figures,
    new_figure_manager,
    new_figure_manager_given_figure,
)

#: the smallest text a lecture figure may use (pt): 9 pt is readable on a laptop at 100 % zoom
MIN_FONT_PT = 9.0
#: two labels overlap when their drawn boxes share more than this share of the smaller box's area
MAX_OVERLAP = 0.05


class FigureAuditError(AssertionError):
    """A lecture figure breaks a readability rule (what and where is in the message)."""


def _name(fig) -> str:
    """The figure's titles, to tell the student (and the test log) which figure is meant."""
    titles = [fig._suptitle.get_text()] if getattr(fig, "_suptitle", None) is not None else []
    titles += [ax.get_title() for ax in fig.axes if ax.get_title()]
    return "; ".join(t for t in titles if t) or f"figure {fig.number}"


def _shown(text: matplotlib.text.Text) -> bool:
    return text.get_visible() and bool(text.get_text().strip()) and text.figure is not None


def _extent(text: matplotlib.text.Text, ax, renderer):
    """The drawn box of ``text``; a 3-D text is drawn at its projection, which only ``draw`` sets for a moment."""
    if hasattr(text, "get_position_3d"):
        from matplotlib import cbook
        from mpl_toolkits.mplot3d import proj3d

        x, y, z = text.get_position_3d()
        px, py, _ = proj3d.proj_transform(x, y, z, ax.get_proj())
        with cbook._setattr_cm(text, _x=px, _y=py):
            return text.get_window_extent(renderer)
    return text.get_window_extent(renderer)


def figure_problems(fig) -> list[str]:
    """What in ``fig`` breaks the rules above, one line each (empty when it is fine)."""
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()  # positions and 3-D projections are known only once drawn
    renderer = canvas.get_renderer()
    problems = []
    small = {}
    for text in fig.findobj(matplotlib.text.Text):
        if _shown(text) and text.get_fontsize() < MIN_FONT_PT - 1e-9:
            small.setdefault((text.get_text().strip()[:40], text.get_fontsize()), None)
    for label, size in small:
        problems.append(f"text {label!r} is {size:g} pt (at least {MIN_FONT_PT:g} pt)")
    for ax in fig.axes:
        labels = [t for t in ax.texts if _shown(t)]
        boxes = [_extent(t, ax, renderer) for t in labels]
        for i in range(len(labels)):
            for j in range(i + 1, len(labels)):
                share = _overlap(boxes[i], boxes[j])
                if share > MAX_OVERLAP:
                    where = f" in {ax.get_title()!r}" if ax.get_title() else ""
                    problems.append(f"labels {labels[i].get_text()!r} and {labels[j].get_text()!r} overlap{where} "
                                    f"({100 * share:.0f} % of the smaller)")
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None] + list(fig.legends)
    for legend in legends:
        if not legend.get_visible():
            continue
        box = legend.get_window_extent(renderer)
        inside = set(legend.findobj(matplotlib.text.Text))
        for text in fig.findobj(matplotlib.text.Text):
            if text in inside or not _shown(text):
                continue
            ax = text.axes
            other = _extent(text, ax, renderer) if ax is not None else text.get_window_extent(renderer)
            if _overlap(box, other) > MAX_OVERLAP:
                problems.append(f"the legend covers {text.get_text().strip()[:40]!r}")
    return problems


def _overlap(a, b) -> float:
    """The share of the smaller of two boxes that lies in both (0 when they are apart)."""
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    smaller = min(a.width * a.height, b.width * b.height)
    return w * h / smaller if w > 0 and h > 0 and smaller > 0 else 0.0


def show(close=None, block=None):
    """Audit every open figure, then show them as the inline backend does; raise if one broke a rule."""
    found = []
    for manager in Gcf.get_all_fig_managers():
        fig = manager.canvas.figure
        found += [f"{_name(fig)}: {p}" for p in figure_problems(fig)]
    _inline.show(close, block)
    if found:
        raise FigureAuditError("this figure is hard to read:\n  " + "\n  ".join(found))
