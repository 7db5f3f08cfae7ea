"""What every subcommand shares: one frame-range parser, and one way to fail on bad input.

- Frame ranges are Python slices everywhere (``vo``, ``evaluate``, ``subsample`` and what
  comes later): ``a:b`` is frames a .. b-1, ``:51`` is frames 0-50, ``10:`` runs to the
  end, negative numbers count from the end (``-20:`` is the last 20 frames). Unlike a
  slice, a range that selects nothing (``5:3``) or reaches past the frames present is an
  error (:func:`dpclite.geometry.trajectory.resolve_frames` checks it against the data).
- A subcommand that meets bad input raises ``ValueError`` or ``OSError`` (a
  ``FileNotFoundError``, ``dpclite.kitti.KittiFormatError``, ...) whose message names the
  file or argument; ``python -m dpclite`` prints that one line and exits with code 2
  (``DPCLITE_DEBUG=1`` shows the traceback instead).
"""

from __future__ import annotations

import argparse
import math
import re

EXIT_BAD_INPUT = 2

_INT = r"\s*(-?\d+)?\s*"
_RANGE = re.compile(rf"^{_INT}:{_INT}$")


def parse_frames(text: str | None, flag: str = "--frames") -> tuple[int | None, int | None] | None:
    """``"a:b"`` -> ``(a, b)`` with Python slice semantics (either part may be empty: None).

    None stays None (all frames). Raises ValueError for anything that is not ``a:b`` with
    integer (possibly negative) parts, and for ranges that are empty whatever the number
    of frames (``5:3``, ``3:3``, ``-2:-5``).
    """
    if text is None:
        return None
    m = _RANGE.match(str(text))
    if not m:
        raise ValueError(f"{flag} {text!r}: expected a:b (frames a..b-1, Python slice; either part may be "
                         f"empty, negative counts from the end), e.g. 0:51, :51, 10:")
    a, b = (None if g is None else int(g) for g in m.groups())
    if a is not None and b is not None and (a >= 0) == (b >= 0) and b <= a:
        raise ValueError(f"{flag} {text!r}: selects no frame (need a < b)")
    return a, b


def parse_pair(text: str, layout: str, example: str, minimum: int = 1, flag: str = "size") -> tuple[int, int]:
    """``"AxB"`` (case and spaces ignored) -> ``(A, B)``, both integers >= ``minimum``.

    ``layout`` names the two numbers for the error message (``"WIDTHxHEIGHT"``, ``"HxW"``).
    """
    parts = str(text).lower().replace(" ", "").split("x")
    try:
        a, b = (int(p) for p in parts)
    except ValueError:
        raise ValueError(f"{flag} must look like {layout}, e.g. {example}; got {text!r}") from None
    if a < minimum or b < minimum:
        raise ValueError(f"{flag} {text!r}: both numbers must be at least {minimum}")
    return a, b


def frames_argument(value: str):
    """``type=`` for argparse: a parsed frame range, or argparse's own one-line error."""
    try:
        return parse_frames(value)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def require_positive(flag: str, value: int | None) -> None:
    """A one-line ValueError naming ``flag`` when ``value`` is given and below 1."""
    if value is not None and value < 1:
        raise ValueError(f"{flag} must be >= 1, got {value}")


def require_trim(value: float | None) -> None:
    """A one-line ValueError when ``--trim`` (robust standard deviations) is given and not a positive number."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ValueError(f"--trim must be a positive number of robust standard deviations, got {value}")
