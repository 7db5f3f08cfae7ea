"""Tests of dpclite.plotting: which backends open a window (``off_screen`` switches away from those only)."""

from __future__ import annotations

from dpclite.plotting import is_window_backend


def test_window_backends():
    assert all(is_window_backend(b) for b in ("TkAgg", "QtAgg", "qt5agg", "GTK4Agg", "MacOSX", "WXAgg", "nbAgg"))
    assert not any(is_window_backend(b) for b in ("Agg", "agg", "svg", "pdf", "cairo",
                                                  "module://matplotlib_inline.backend_inline"))
