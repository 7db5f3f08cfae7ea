"""SO(3)/SE(3) Lie groups (``lie``, chapter 1) and trajectory algebra (``trajectory``)."""
