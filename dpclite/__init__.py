"""dpclite: a from-first-principles re-implementation of DPC-Net (Peretroukhin & Kelly, RA-L 2018).

One subpackage per part of the pipeline, each module one concept that names the chapter
(notebook) explaining it:

- ``dpclite.geometry``: SO(3)/SE(3) (``lie``, chapter 1) and trajectory algebra (``trajectory``).
- ``dpclite.learning``: the geodesic correction losses (``losses``, chapter 2).
- ``dpclite.datasets``: KITTI I/O and subsampling (``kitti``, ``subsample``, chapter 3), the
  synthetic world (``sim``, ``sim_world``, ``sim_render``) and radial distortion
  (``distortion``, chapter 4).
- ``dpclite.odometry``: the stereo camera model, features and the S-VO (``stereo_camera``,
  ``stereo_features``, ``vo``, chapter 5).
- ``dpclite.learning`` also holds the learning half: correction targets (``targets``, eq. 1),
  the blind correctors (``baselines``), DPC-Net (``dpcnet``, figure 2), its inputs
  (``images``, ``dataset``), training (``train``) and correction (``correct``), chapter 7.
- ``dpclite.fusion``: pose-graph relaxation of corrections with the VO (``posegraph``, eqs. 21-25,
  chapter 8).
- ``dpclite.evaluation``: trajectory metrics and the ``evaluate`` command (``metrics``,
  ``evaluate``, chapter 3); where the S-VO's error comes from and what blind corrections remove
  (``ablation``, chapter 6); tables and figures of the paper's experiment (``tables``, ``plots``).
- top level: the command line (``__main__``, ``cli``), content fingerprints for caches
  (``cache``), data folders, the scale knob and the worker count (``paths``), work side by side
  (``parallel``), the course runner
  (``course``) and the plot style (``plotting``).

Every module stays importable under its short name as well (``dpclite.lie`` is
``dpclite.geometry.lie``): the alias table below maps one to the other, so code written
against the flat layout keeps working and both names give the same module object.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys

__version__ = "0.1.0"

#: short name -> the module that holds it
ALIASES = {
    "lie": "dpclite.geometry.lie",
    "trajectory": "dpclite.geometry.trajectory",
    "losses": "dpclite.learning.losses",
    "kitti": "dpclite.datasets.kitti",
    "subsample": "dpclite.datasets.subsample",
    "sim": "dpclite.datasets.sim",
    "sim_world": "dpclite.datasets.sim_world",
    "sim_render": "dpclite.datasets.sim_render",
    "distortion": "dpclite.datasets.distortion",
    "stereo_camera": "dpclite.odometry.stereo_camera",
    "stereo_features": "dpclite.odometry.stereo_features",
    "vo": "dpclite.odometry.vo",
    "metrics": "dpclite.evaluation.metrics",
    "evaluate": "dpclite.evaluation.evaluate",
    "ablation": "dpclite.evaluation.ablation",
}


class _AliasLoader(importlib.abc.Loader):
    """Loads ``dpclite.<short>`` as the module it aliases (no second copy)."""

    def __init__(self, target: str):
        self.target = target

    def create_module(self, spec):
        return importlib.import_module(self.target)

    def exec_module(self, module):  # the target module is already executed
        pass


class _AliasFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        prefix, _, short = fullname.partition(".")
        if prefix != __name__ or short not in ALIASES:
            return None
        return importlib.util.spec_from_loader(fullname, _AliasLoader(ALIASES[short]))


if not any(isinstance(f, _AliasFinder) for f in sys.meta_path):
    sys.meta_path.insert(0, _AliasFinder())
