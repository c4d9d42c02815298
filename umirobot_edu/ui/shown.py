"""One way for the course's widgets to appear in a cell, on ipywidgets 7 (Google Colab's) and 8.

A class that holds its ipywidgets tree in ``self.widget`` and derives from
:class:`ShownWidget` shows that tree when it ends a cell (``panel`` on the
last line) or is passed to ``display``. It asks IPython to display the
widget rather than forwarding the widget's ``_repr_mimebundle_``, which
ipywidgets 7 does not have.
"""
from __future__ import annotations


class ShownWidget:
    """Mixin: ``display(obj)`` shows ``obj.widget``."""

    widget: object

    def _ipython_display_(self) -> None:
        from IPython.display import display

        display(self.widget)
