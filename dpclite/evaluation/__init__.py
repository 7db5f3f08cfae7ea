"""Scoring trajectories: m-ATE, c-ATE, segment errors (``metrics``) and the ``evaluate`` command (chapter 3)."""
