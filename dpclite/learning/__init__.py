"""Learning corrections: the SE(3)/SO(3) geodesic losses and both Jacobian methods (``losses``, chapter 2)."""
