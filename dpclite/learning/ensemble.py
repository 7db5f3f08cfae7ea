"""Several trained correctors of one kind as one: the mean of their corrections (beyond the paper).

One training run is one draw: the same network trained with another seed predicts other
corrections, and the share of the S-VO's error it removes moves by tens of points (chapter 9).
An ensemble averages the members' predicted ``xi`` (eq. 4) in the Lie algebra; the
corrections are small, so the mean of the vectors is the first-order mean of the
transforms ``exp(xi^)``. Its Sigma_c for the pose graph (eq. 24) is the mean of the members'
(each the second moment of that member's residuals on the validation sequence): by Jensen's
inequality the averaged corrector's own second moment is no larger, so the pose graph trusts
the ensemble at most as much as it deserves.
"""

from __future__ import annotations

import numpy as np


class EnsembleCorrector:
    """The mean correction of ``members`` (:class:`dpclite.learning.correct.LoadedCorrector` of the same
    kind, target, camera and image size), with the interface of one."""

    def __init__(self, members: list):
        if len(members) < 1:
            raise ValueError("an ensemble needs at least one corrector")
        first = members[0]
        for m in members[1:]:
            for what in ("kind", "target", "camera", "size"):
                if getattr(m, what) != getattr(first, what):
                    raise ValueError(f"{m.source}: {what} {getattr(m, what)!r}, but {first.source} has "
                                     f"{getattr(first, what)!r}; an ensemble's members must agree")
        self.members = list(members)
        self.kind, self.target, self.camera, self.size = first.kind, first.target, first.camera, first.size
        self.source = " + ".join(m.source for m in members)
        self.payload = dict(first.payload)
        for key in ("residual_covariance", "covariance"):
            values = [m.payload.get(key) for m in members]
            self.payload[key] = None if any(v is None for v in values) else \
                np.mean([np.asarray(v, dtype=np.float64) for v in values], axis=0).tolist()

    @property
    def sees_images(self) -> bool:
        return self.members[0].sees_images

    def predict(self, samples, frames: dict | None = None, batch_size: int = 128,
                shuffle_images: np.random.Generator | None = None) -> np.ndarray:
        """``xi`` ``[N, 6]``: the mean of the members' predictions (the same image shuffle for each)."""
        state = None if shuffle_images is None else shuffle_images.bit_generator.state
        out = []
        for m in self.members:
            if state is not None:
                shuffle_images.bit_generator.state = state
            out.append(m.predict(samples, frames, batch_size, shuffle_images))
        return np.mean(out, axis=0)
