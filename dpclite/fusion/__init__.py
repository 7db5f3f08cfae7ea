"""Fusing low-rate pose corrections with high-rate VO: pose-graph relaxation (``posegraph``, paper eqs. 21-25, figure 3)."""
