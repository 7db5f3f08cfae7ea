"""One shared plot style for every chapter (every plot cell of the course uses it), and drawing
figures off screen without taking a notebook's own backend away (:func:`off_screen`)."""

from __future__ import annotations

from contextlib import contextmanager

import matplotlib

STYLE = {
    "figure.figsize": (7.0, 4.0),
    "figure.dpi": 100,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "font.size": 10,
    "legend.frameon": False,
    "image.cmap": "gray",
}


def use_course_style() -> None:
    """Apply the course's matplotlib style (call once at the top of a notebook)."""
    matplotlib.rcParams.update(STYLE)


#: matplotlib's built-in backends that open no window (a notebook's inline backend is a ``module://`` one)
FILE_BACKENDS = ("agg", "cairo", "pdf", "pgf", "ps", "svg", "template")


def is_window_backend(backend: str) -> bool:
    """Whether matplotlib's ``backend`` draws into a window toolkit (Tk, Qt, GTK, wx, macOS, web):
    everything but the file backends and the ``module://`` ones such as a notebook's inline backend."""
    name = backend.lower()
    return not (name in FILE_BACKENDS or name.startswith("module://"))


@contextmanager
def off_screen():
    """Draw figures that are only saved: under a window toolkit's backend switch to Agg (no window, no
    display needed) and back afterwards; any other backend (a notebook's inline one, Agg) is left alone,
    so the caller's own figures still show."""
    import matplotlib.pyplot as plt

    backend = plt.get_backend()
    gui = is_window_backend(backend)
    if gui:
        plt.switch_backend("Agg")
    try:
        yield
    finally:
        if gui:
            plt.switch_backend(backend)
