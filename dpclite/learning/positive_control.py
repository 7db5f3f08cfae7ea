"""A positive control for DPC-Net: drives whose ground truth carries a correction only the images reveal (chapter 7).

If the networks learn little, is it the world or the network? This module plants something to learn,
known exactly, and measures whether the course's own training learns it.

- **Carrier**: each frame's left-image mean brightness, standardised over the drive, ``z_k`` (it varies
  with the view, the light and the auto-exposure; nothing is re-rendered, so the S-VO's cached run holds).
- **Plant** (:func:`plant`): a heading offset ``psi_k = scale_rad * z_k`` about the camera's y axis,
  ``G'_k = G_k exp([0, 0, 0, 0, psi_k, 0]^)``, in a hard-linked copy of the drives. A window's target
  (eq. 1) gains the planted part ``R_i^-1 T_ij R_j T_ij^-1`` (:func:`planted_part`): a function of the two
  frames the network sees, and of nothing a blind correction sees.
- **Score** (:func:`planted_r2`): ``R^2 = 1 - sum |pred - planted|^2 / sum |planted - mean|^2`` on the
  held-out windows, ``pred`` the corrector's ``xi`` minus the natural target ``log(T*_i)``; a constant
  scores at most 0. The yaw component is the headline (every corrector outputs it).
- **Segment error** (eq. 32): the share of the error the plant adds that the fused (eqs. 21-25)
  plant-aligned part of each correction removes (:func:`plant_gains`, :func:`aligned`), at the windows'
  end frames (inside a window the plant follows frames no corrector sees).

:func:`run` plants a fold, trains the course's correctors on the copy with the course's code and
budget (cached in ``data/models/``) and scores them, with the shuffled-quads control;
:func:`predicted_vs_planted_figure` draws the chapter's scatter.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import shutil
import time
from pathlib import Path

import numpy as np

from dpclite.geometry.lie import normalize, se3_exp, se3_inv, se3_log

KIND = "dpclite-positive-control"
VERSION = 1
MANIFEST = "manifest.json"
MARKER = ".positive-control-building"  # written before the first file, removed after the manifest
YAW = 4  # phi_y in xi = [rho; phi]
COMPONENTS = {"yaw": (4,), "rotation": (3, 4, 5), "translation": (0, 1, 2), "pose": (0, 1, 2, 3, 4, 5)}
SCORED = ("yaw", "rotation", "pose")
#: The plant's own axes: its rotation about y (phi_y) and the sideways translation it implies (rho_x,
#: ``-psi_j (y x t_ij)``); its other components are two orders of magnitude smaller.
PLANT_AXES = {0: "rho_x", 4: "phi_y"}
#: The axes a corrector of each target can correct (pose: all; rotation and yaw networks: no translation).
TARGET_AXES = {"pose": (0, 1, 2, 3, 4, 5), "rotation": (3, 4, 5), "yaw": (4,)}
#: The correctors :func:`run` trains by default: the names of :data:`dpclite.paper.CORRECTORS`.
DEFAULT_CORRECTORS = ("pose", "rotation", "yaw", "constant", "linear")
NETWORK_TARGETS = {"pose": "pose", "rotation": "rotation", "yaw": "yaw"}
#: Segment starts on the window-end trajectory (frames 0, dp, 2 dp, ...): one at every window end.
SEGMENT_STEP = 1
SEGMENT_KEYS = ("seg_trans_pct", "seg_rot_millideg_per_m")


# --------------------------------------------------------------------------- the carrier
def carrier(seq, camera: str = "gray") -> tuple[np.ndarray, np.ndarray]:
    """``(z, b)``: each frame's left-image mean brightness ``b`` (0-255) of the ``camera`` pair (``gray``:
    camera 0, ``colour``: camera 2, the mean over its three channels) of ``seq`` (a
    :class:`dpclite.datasets.kitti.Sequence`), and ``z``, ``b`` standardised over the drive."""
    from dpclite.learning.images import CAMERA_PAIRS

    if camera not in CAMERA_PAIRS:
        raise ValueError(f"camera must be one of {sorted(CAMERA_PAIRS)}, got {camera!r}")
    cam = CAMERA_PAIRS[camera][0]
    n = seq.frames_available(cam)
    if n == 0:
        raise FileNotFoundError(f"{seq.path}: no image_{cam} folder: the {camera} carrier needs the left "
                                f"{camera} images")
    b = np.array([float(np.mean(seq.image(i, cam))) for i in range(n)], dtype=np.float64)
    spread = float(b.std())
    if not spread > 1e-9 * max(1.0, float(np.abs(b).max())):
        raise ValueError(f"{seq.path}: every image_{cam} frame has the same mean brightness ({b[0]:.4g}): "
                         f"no carrier to plant a correction on")
    return (b - b.mean()) / spread, b


def planted_poses(G, psi) -> np.ndarray:
    """``G'_k = G_k exp([0, 0, 0, 0, psi_k, 0]^)`` re-based onto its first pose (``[N, 4, 4]``)."""
    G = np.asarray(normalize(np.asarray(G, dtype=np.float64)))
    psi = np.asarray(psi, dtype=np.float64).ravel()
    if G.ndim != 3 or G.shape[1:] != (4, 4) or psi.shape[0] != G.shape[0]:
        raise ValueError(f"planted_poses: {G.shape} poses and {psi.shape[0]} angles must be [N, 4, 4] and [N]")
    xi = np.zeros((len(psi), 6))
    xi[:, YAW] = psi
    Gp = G @ np.asarray(se3_exp(xi))
    return np.asarray(normalize(se3_inv(Gp[0]) @ Gp))


# --------------------------------------------------------------------------- the planted copy
def _check_scale(scale_rad) -> float:
    try:
        s = float(scale_rad)
    except (TypeError, ValueError):
        raise ValueError(f"scale_rad must be a positive number of radians, got {scale_rad!r}") from None
    if isinstance(scale_rad, bool) or not (math.isfinite(s) and s > 0):
        raise ValueError(f"scale_rad must be a positive number of radians, got {scale_rad!r}")
    if s > 0.1:
        raise ValueError(f"scale_rad {s:g} rad: the plant must stay a small angle (at most 0.1 rad; a few mrad)")
    return s


def _seq_ids(root: Path, seq_ids) -> list[str]:
    from dpclite.datasets.kitti import list_sequences, normalise_seq_id

    if isinstance(seq_ids, (str, int)):
        seq_ids = [seq_ids]
    ids = [normalise_seq_id(s) for s in seq_ids]
    if not ids:
        raise ValueError("plant: no sequences given")
    twice = sorted({s for s in ids if ids.count(s) > 1})
    if twice:
        raise ValueError(f"plant: sequence(s) {', '.join(twice)} given twice")
    present = list_sequences(root)
    missing = [s for s in ids if s not in present]
    if missing:
        raise FileNotFoundError(f"{root}: no sequence {', '.join(missing)} "
                                f"(sequences present: {', '.join(present) or 'none'})")
    return ids


def _read_manifest(out: Path) -> dict | None:
    try:
        found = json.loads((out / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return found if isinstance(found, dict) else None


def _check_out(root: Path, out: Path) -> None:
    """``out`` may be (re)written: absent, empty, or a planted copy (its manifest or its build marker)."""
    r, o = root.resolve(), out.resolve()
    if o == r or r in o.parents:
        raise ValueError(f"{out}: the planted copy cannot live inside its source dataset {root}")
    if o in r.parents:
        raise ValueError(f"{out}: holds the source dataset {root}; give a folder of its own")
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a folder")
    if not out.is_dir() or not any(out.iterdir()):
        return
    if (out / MARKER).is_file():
        return
    found = _read_manifest(out)
    if found is None or found.get("kind") != KIND:
        raise ValueError(f"{out}: holds something else (no positive-control manifest); "
                         f"give an empty or a new folder for the planted copy")


def _source_files(seq_path: Path) -> list[tuple[str, Path]]:
    """The files a planted sequence links: ``calib.txt``, ``times.txt`` and every image, as
    ``(path relative to the sequence folder, path)``, sorted."""
    out = [(n, seq_path / n) for n in ("calib.txt", "times.txt")]
    for folder in sorted(p for p in seq_path.iterdir() if p.is_dir() and p.name.startswith("image_")):
        out.extend((f"{folder.name}/{f.name}", f) for f in sorted(folder.iterdir()) if f.is_file())
    return out


def _stamp(files) -> str:
    """A hash of the names, sizes and modification times of ``files`` (``(name, path)`` pairs): cheap to
    recompute (one ``stat`` each); equal for a file and its hard link or its ``copy2``."""
    h = hashlib.sha1()
    for name, path in files:
        st = os.stat(path)
        h.update(f"{name}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def _link(src: Path, dst: Path) -> str:
    """A hard link of ``src`` at ``dst`` (a copy where the file system refuses one): ``"hard"`` or ``"copy"``."""
    try:
        os.link(src, dst)
        return "hard"
    except OSError:
        shutil.copy2(src, dst)
        return "copy"


def _intact(root: Path, out: Path, found: dict) -> bool:
    from dpclite.cache import file_digest

    try:
        for s, info in found["carrier"].items():
            src = _source_files(root / "sequences" / s)
            dst = [(n, out / "sequences" / s / n) for n, _ in src]
            if _stamp(src) != info["source_stamp"] or _stamp(dst) != info["source_stamp"]:
                return False
            if file_digest(root / "poses" / f"{s}.txt") != info["source_poses_sha1"]:
                return False
            if file_digest(out / "poses" / f"{s}.txt") != info["planted_poses_sha1"]:
                return False
    except (OSError, KeyError, TypeError):
        return False
    return True


def plant(root, out, seq_ids, scale_rad: float, camera: str = "gray", progress=None) -> Path:
    """Write a KITTI-layout copy of sequences ``seq_ids`` of ``root`` under ``out`` whose ground truth
    carries the plant (module docstring): ``sequences/NN/{calib.txt, times.txt, image_*}`` hard links of
    the original's files (copies where the file system refuses a hard link), ``poses/NN.txt`` the planted
    ``G'`` (re-based), ``manifest.json`` the parameters, each drive's carrier ``z`` and brightness, and
    stamps of the sources. Returns ``out``.

    Hard links rather than symbolic ones: the course's caches key on the files under a dataset root
    (:func:`dpclite.cache.dataset_files` does not enter linked folders, and a linked ``calib.txt``
    resolves outside the root), and a hard link is the original's file for every reader, so the S-VO
    and resized-frame caches (keyed on content) hit on the copy.

    Cached: a second call with the same source, sequences, ``scale_rad`` and ``camera`` whose copy is
    intact (same sources, nothing missing) returns at once; other parameters rebuild it. ``out`` must be
    absent, empty or a planted copy; ``scale_rad`` in (0, 0.1] rad; ``camera`` the pair whose left image
    carries the plant (``gray`` or ``colour``). Unknown sequences, a sequence without ground truth or
    without the carrier's images raise FileNotFoundError, other bad input ValueError.
    """
    from dpclite.learning.images import CAMERA_PAIRS

    say = progress or (lambda m: None)
    root, out = Path(root), Path(out)
    scale = _check_scale(scale_rad)
    if camera not in CAMERA_PAIRS:
        raise ValueError(f"camera must be one of {sorted(CAMERA_PAIRS)}, got {camera!r}")
    if not (root / "sequences").is_dir():
        raise FileNotFoundError(f"{root}: not a KITTI-layout dataset (no sequences/ folder)")
    ids = _seq_ids(root, seq_ids)
    _check_out(root, out)
    wanted = dict(kind=KIND, version=VERSION, source=str(root.resolve()), sequences=ids, scale_rad=scale,
                  camera=camera)

    def cached() -> bool:
        found = _read_manifest(out)
        return found is not None and all(found.get(k) == v for k, v in wanted.items()) and _intact(root, out, found)

    if cached():
        return out
    from dpclite.datasets.sim import _build_lock  # the course's builders' lock: <out>.lock holding the pid

    with _build_lock(out):  # another process may be planting the same copy right now
        if cached():
            return out
        _check_out(root, out)
        return _build(root, out, ids, scale, camera, wanted, say)


def _build(root: Path, out: Path, ids: list[str], scale: float, camera: str, wanted: dict, say) -> Path:
    from dpclite.cache import file_digest
    from dpclite.datasets.kitti import Sequence, write_poses
    from dpclite.learning.images import CAMERA_PAIRS

    seqs = [Sequence(root, s) for s in ids]
    for seq in seqs:
        if seq.poses is None:
            raise FileNotFoundError(f"{root / 'poses' / (seq.seq_id + '.txt')}: missing ground truth; "
                                    f"sequence {seq.seq_id} cannot carry a planted correction")
        if seq.frames_available(CAMERA_PAIRS[camera][0]) == 0:
            raise FileNotFoundError(f"{seq.path}: no image_{CAMERA_PAIRS[camera][0]} folder: the {camera} "
                                    f"carrier needs the left {camera} images")
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text(json.dumps(wanted))
    (out / MANIFEST).unlink(missing_ok=True)
    for sub in ("sequences", "poses"):
        if (out / sub).exists():
            shutil.rmtree(out / sub)
    info, how = {}, set()
    for seq in seqs:
        say(f"plant: sequence {seq.seq_id}: linking, reading the carrier, writing the planted poses")
        src = _source_files(seq.path)
        for name, path in src:
            dst = out / "sequences" / seq.seq_id / name
            dst.parent.mkdir(parents=True, exist_ok=True)
            how.add(_link(path, dst))
        z, b = carrier(seq, camera)
        z = np.round(z, 6)  # as the manifest keeps it: the plant is exactly scale_rad times the recorded z
        psi = np.zeros(len(seq.poses))
        psi[:len(z)] = scale * z  # frames listed beyond the images (none in the course's worlds) keep their heading
        pose_file = write_poses(out / "poses" / f"{seq.seq_id}.txt", planted_poses(seq.poses, psi))
        info[seq.seq_id] = dict(n_frames=int(len(z)), brightness_mean=float(b.mean()), brightness_std=float(b.std()),
                                psi_std_rad=float(np.std(psi[:len(z)])), z=[float(v) for v in z],
                                source_stamp=_stamp(src),
                                source_poses_sha1=file_digest(root / "poses" / f"{seq.seq_id}.txt"),
                                planted_poses_sha1=file_digest(pose_file))
    manifest = dict(wanted, links=sorted(how), carrier=info, seconds=round(time.perf_counter() - t0, 2),
                    plant="G'_k = G_k exp([0,0,0,0,scale_rad*z_k,0]^), re-based; z_k the left image's mean "
                          "brightness standardised over the drive")
    tmp = out / f"{MANIFEST}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(manifest, indent=1))
    tmp.replace(out / MANIFEST)
    (out / MARKER).unlink(missing_ok=True)
    return out


def read_carrier(planted_root, seq_id: str) -> np.ndarray:
    """The carrier ``z`` of a planted copy's sequence, from its manifest."""
    found = _read_manifest(Path(planted_root))
    if found is None or found.get("kind") != KIND:
        raise FileNotFoundError(f"{planted_root}: not a planted copy (no positive-control manifest)")
    if seq_id not in found["carrier"]:
        raise ValueError(f"{planted_root}: no planted sequence {seq_id} (planted: {', '.join(found['carrier'])})")
    return np.asarray(found["carrier"][seq_id]["z"], dtype=np.float64)


# --------------------------------------------------------------------------- the planted part and its score
def planted_part(G, G_planted, dp: int, starts) -> np.ndarray:
    """``log(T*'_i T*_i^-1)`` ``[n, 6]`` (``[rho; phi]``) of the windows ``(i, i + dp)``, ``i`` in ``starts``:
    the planted part of the targets (eq. 1 with and without the plant), ``T'_ij T_ij^-1`` with
    ``T_ij = G_i^-1 G_j`` (the VO's estimate cancels). ``G``, ``G_planted``: ``[N, 4, 4]`` poses ``T_0k`` of
    the same frames (either may be re-based)."""
    G = np.asarray(G, dtype=np.float64)
    Gp = np.asarray(G_planted, dtype=np.float64)
    if G.ndim != 3 or G.shape[1:] != (4, 4) or Gp.shape != G.shape:
        raise ValueError(f"planted_part: the poses {G.shape} and the planted poses {Gp.shape} must both be "
                         f"[N, 4, 4] poses of the same frames")
    if isinstance(dp, bool) or int(dp) != dp or dp < 1:
        raise ValueError(f"planted_part: dp must be a positive integer, got {dp!r}")
    dp = int(dp)
    s = np.asarray(starts).ravel()
    if s.size and (not np.all(np.mod(s, 1) == 0) or s.min() < 0 or s.max() + dp >= len(G)):
        raise ValueError(f"planted_part: window starts must be integers in [0, {len(G) - dp - 1}] "
                         f"for dp {dp} of {len(G)} poses, got {s.min()}..{s.max()}")
    s = s.astype(int)
    G, Gp = np.asarray(normalize(G)), np.asarray(normalize(Gp))
    T = se3_inv(G[s]) @ G[s + dp]
    Tp = se3_inv(Gp[s]) @ Gp[s + dp]
    return np.asarray(se3_log(Tp @ se3_inv(T), check=False)).reshape(-1, 6)


def _components(components) -> tuple[int, ...]:
    if isinstance(components, str):
        if components not in COMPONENTS:
            raise ValueError(f"components must be one of {sorted(COMPONENTS)} or indices 0-5, got {components!r}")
        return COMPONENTS[components]
    idx = tuple(int(c) for c in np.atleast_1d(components))
    if not idx or any(c < 0 or c > 5 for c in idx) or len(set(idx)) != len(idx):
        raise ValueError(f"components must be distinct indices 0-5 of xi = [rho; phi], got {components!r}")
    return idx


def planted_r2(pred, planted, components="yaw") -> float:
    """``1 - sum |pred - planted|^2 / sum |planted - mean(planted)|^2`` over ``components`` (``yaw``:
    ``phi_y``, index 4; ``rotation``: 3:6; ``translation``: 0:3; ``pose``: all six; or indices), the
    means per component over the windows. ``pred``, ``planted``: ``[n, 6]``: a corrector's ``xi`` minus
    the natural target, and the planted-world target minus the natural one (module docstring). 1 for a
    perfect prediction, at most 0 for any constant."""
    idx = _components(components)
    p = np.asarray(pred, dtype=np.float64)
    y = np.asarray(planted, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 6 or y.shape != p.shape:
        raise ValueError(f"planted_r2: pred {p.shape} and planted {y.shape} must both be [n, 6]")
    if len(y) < 2:
        raise ValueError(f"planted_r2: {len(y)} window(s); need at least 2")
    if not (np.isfinite(p).all() and np.isfinite(y).all()):
        raise ValueError("planted_r2: non-finite predictions or planted parts")
    p, y = p[:, idx], y[:, idx]
    ss = float(((y - y.mean(axis=0)) ** 2).sum())
    if not ss > 0:
        raise ValueError(f"planted_r2: the planted part does not vary over the windows in components {list(idx)}")
    return 1.0 - float(((p - y) ** 2).sum()) / ss


# --------------------------------------------------------------------------- the experiment
def default_out(root, scale_rad: float, camera: str = "gray") -> Path:
    """Where :func:`run` puts the planted copy of ``root``: beside it, ``<name>-planted-<mrad>mrad[-colour]``."""
    root = Path(root)
    return root.parent / (f"{root.name}-planted-{_check_scale(scale_rad) * 1e3:g}mrad"
                          + ("" if camera == "gray" else f"-{camera}"))


def _segments(est, gt, dp: int | None) -> dict:
    """Mean segment errors (eq. 32) of ``est`` against ``gt``: at every frame with the devkit's starts
    (``dp`` None) or on the window-end frames 0, dp, 2 dp, ... with a start at each."""
    from dpclite.evaluation.metrics import evaluate_trajectory

    if dp is None:
        ev = evaluate_trajectory(est, gt)
    else:
        n_win = (len(gt) - 1) // dp
        idx = np.arange(0, n_win * dp + 1, dp)
        ev = evaluate_trajectory(np.asarray(est)[idx], np.asarray(gt)[idx], step=SEGMENT_STEP)
    return {k: _f(ev[k]) for k in SEGMENT_KEYS}


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _removed(before: dict, after: dict) -> dict:
    from dpclite.evaluation.tables import removed_pct

    return {k: _f(removed_pct(before[k], after[k])) for k in SEGMENT_KEYS}


def _r2_all(pred, planted) -> dict:
    return {c: _f(planted_r2(pred, planted, c)) for c in SCORED}


def plant_gains(pred, planted, axes=None) -> dict[int, float]:
    """Per axis ``k`` of the plant (:data:`PLANT_AXES`), the least-squares gain of ``pred[:, k]`` on
    ``planted[:, k]`` over the windows (with an intercept, which is not kept): the share of the plant a
    corrector's prediction carries (1: all of it, 0: none; a constant, or a prediction uncorrelated with the
    plant, gives about 0)."""
    p = np.asarray(pred, dtype=np.float64)
    y = np.asarray(planted, dtype=np.float64)
    out = {}
    for k in (PLANT_AXES if axes is None else axes):
        yk = y[:, k] - y[:, k].mean()
        ss = float(yk @ yk)
        out[k] = float(yk @ (p[:, k] - p[:, k].mean())) / ss if ss > 0 else 0.0
    return out


def aligned(gains: dict, planted) -> np.ndarray:
    """``[n, 6]``: ``gains[k] * planted[:, k]`` on the plant's axes ``k`` given, zero elsewhere: the part of a
    corrector's correction that follows the plant (what :func:`run` fuses for the segment errors)."""
    y = np.asarray(planted, dtype=np.float64)
    out = np.zeros_like(y)
    for k, g in gains.items():
        out[:, k] = g * y[:, k]
    return out


def _fit_carrier(z_i, z_j, y) -> np.ndarray:
    X = np.column_stack([np.ones_like(z_i), z_i, z_j])
    return np.linalg.lstsq(X, y, rcond=None)[0]


def _carrier_design(z, starts, dp) -> tuple[np.ndarray, np.ndarray]:
    return z[starts], z[starts + dp]


def run(root, train, val, test: str, scale_rad: float = 0.005, exp: str = "plain", dp: int | None = None,
        out=None, camera: str | None = None, correctors=DEFAULT_CORRECTORS, epochs: int | None = None,
        max_samples: int | None = None, lr: float | None = None, trim: float | None = None, seed: int = 0,
        scale: str | None = None, progress=None) -> dict:
    """The positive control on one fold of ``root``: plant ``train``, ``val`` and ``test`` (:func:`plant`,
    into ``out``, default :func:`default_out`), train each of ``correctors`` (names of
    :data:`dpclite.paper.CORRECTORS`: by default the pose, rotation and yaw networks and the blind
    constant and linear corrections) on the planted copy with the course's configuration of experiment
    ``exp`` (:func:`dpclite.experiment.train_config`: its training dp, its budget at ``scale`` (the
    course's knob, ``DPCLITE_SCALE`` by default), unless ``epochs`` / ``max_samples`` / ``lr`` (the networks'
    Adam rate) / ``trim`` (the course's gross-failure screen of the training windows, beyond the paper) say
    otherwise; the model cache ``data/models/``, keyed on the planted copy's content and the
    configuration), and score each on the test drive's non-overlapping windows of ``dp`` (default the
    experiment's test dp):

    - ``r2``: :func:`planted_r2` on ``yaw``, ``rotation`` and ``pose``; ``r2_shuffled``: the same with the
      test image quads permuted across windows (networks only; None for the blind ones, which see none);
    - ``gain`` and ``segment``: the share of the plant each corrector's prediction carries on the plant's
      axes, and the share of the plant's segment error (on the exact trajectory, at the window ends and at
      full rate) that the fused plant-aligned part of its correction removes (module docstring); the same
      for the shuffled quads;
    - ``pipeline``: the S-VO and the fused corrected S-VO against the planted ground truth (raw, full rate
      and at the window ends), beside the S-VO against the natural one;

    with the carrier's ceilings (``ceiling``), the natural and planted targets' spread, the budget, the
    wall time and the load average. Returns a JSON-ready dict (:func:`predicted_vs_planted_figure` draws it).

    The budget, measured on the default world (fold 00-03 / 04 / 05, 5 mrad, gray, seeds 0 and 1): at the
    small scale's 4 epochs of 3000 windows the yaw network learns the plant in its first epoch (yaw R^2
    0.97 with both seeds), but the pose and rotation networks first sit on a plateau (they fit the natural
    errors' constant part, the validation loss flat) and leave it in the third to fifth epoch, or not
    within four: seed 0 reaches 0.92 (pose) and 0.73 (rotation), seed 1 stays at the best constant's
    -0.02 for both. With ``epochs=8`` all four reach 0.92-0.95. Neither ``lr`` 3e-4 or 3e-3 nor ``trim``
    3 shortened the plateau (rotation, seed 1, 4 epochs); the carrier's ceiling (0.98) is not the limit.
    """
    import torch

    from dpclite import experiment, paths
    from dpclite.datasets.kitti import Sequence, normalise_seq_id
    from dpclite.fusion.posegraph import fuse_trajectory
    from dpclite.geometry.trajectory import select_frames
    from dpclite.learning.correct import correct_sequence, fusion_covariances, load_corrector
    from dpclite.learning.baselines import BLIND
    from dpclite.learning.dataset import load_sequences
    from dpclite.learning.dpcnet import PRESETS
    from dpclite.learning.targets import ROBUST_SIGMA, correction_samples
    from dpclite.paper import CORRECTORS, TRUTH_SIGMA_C_SCALE

    say = progress or (lambda m: None)
    t_start = time.perf_counter()
    load_before = os.getloadavg()
    root = Path(root)
    train = [normalise_seq_id(s) for s in ([train] if isinstance(train, (str, int)) else train)]
    val, test = normalise_seq_id(val), normalise_seq_id(test)
    if not train:
        raise ValueError("run: no training sequences")
    every = train + [val, test]
    if len(set(every)) != len(every):
        raise ValueError(f"run: the training ({', '.join(train)}), validation ({val}) and test ({test}) "
                         f"sequences must be different")
    correctors = (correctors,) if isinstance(correctors, str) else tuple(correctors)
    unknown = [c for c in correctors if c not in CORRECTORS]
    if unknown or not correctors:
        raise ValueError(f"run: unknown corrector(s) {', '.join(unknown) or '(none given)'}; "
                         f"choose among {', '.join(CORRECTORS)}")
    if exp not in experiment.DP:
        raise ValueError(f"run: experiment must be one of {sorted(experiment.DP)}, got {exp!r}")
    test_dp = experiment.DP[exp][1] if dp is None else dp
    if isinstance(test_dp, bool) or int(test_dp) != test_dp or test_dp < 1:
        raise ValueError(f"run: dp must be a positive integer, got {dp!r}")
    test_dp = int(test_dp)
    _check_scale(scale_rad)
    if lr is not None and not (isinstance(lr, (int, float)) and math.isfinite(lr) and lr > 0):
        raise ValueError(f"run: lr must be a positive number, got {lr!r}")
    camera = camera or experiment.camera(root)
    scale = scale or paths.scale()
    out = default_out(root, scale_rad, camera) if out is None else Path(out)

    t0 = time.perf_counter()
    proot = plant(root, out, every, scale_rad, camera, progress=say)
    t_plant = time.perf_counter() - t0
    fold = experiment.Fold(tuple(train), val, (test,))
    size = PRESETS[experiment.network_preset(scale)].input_size
    t0 = time.perf_counter()
    data = {d.seq_id: d for d in load_sequences(proot, every, camera, size, progress=False)}
    t_load = time.perf_counter() - t0

    # the natural targets of the same windows (the same S-VO: the copy's images are the original's)
    def natural_gt(s):
        return select_frames(Sequence(root, s).poses, 0, len(data[s].gt))

    d = data[test]
    gt_nat = natural_gt(test)
    planted_s = d.samples((test_dp,), "nonoverlapping")
    natural_s = correction_samples(gt_nat, d.vo, (test_dp,), "nonoverlapping", seq_id=test)
    planted = planted_s.xi_target - natural_s.xi_target
    part = planted_part(gt_nat, d.gt, test_dp, planted_s.start)
    starts = planted_s.start

    # the carrier's ceilings
    z = read_carrier(proot, test)
    zi, zj = _carrier_design(z, starts, test_dp)
    A_in = _fit_carrier(zi, zj, planted)
    tr_pl = [data[s].samples((test_dp,), "all") for s in train]
    tr_nat = [correction_samples(natural_gt(s), data[s].vo, (test_dp,), "all", seq_id=s) for s in train]
    Xi = np.concatenate([read_carrier(proot, s)[p.start] for s, p in zip(train, tr_pl)])
    Xj = np.concatenate([read_carrier(proot, s)[p.start + test_dp] for s, p in zip(train, tr_pl)])
    A_out = _fit_carrier(Xi, Xj, np.concatenate([p.xi_target for p in tr_pl]))
    carrier_xi = np.column_stack([np.ones_like(zi), zi, zj]) @ A_out
    nat = natural_s.xi_target
    ceiling = {
        "carrier_explains_plant": _r2_all(np.column_stack([np.ones_like(zi), zi, zj]) @ A_in, planted),
        "carrier_corrector": _r2_all(carrier_xi - nat, planted),
        "oracle": _r2_all(planted - nat + nat.mean(axis=0), planted),
        "best_constant": _r2_all(planted_s.xi_target.mean(axis=0) - nat, planted),
    }
    train_nat = np.concatenate([p.xi_target for p in tr_nat])
    spread = {
        "natural_test_std": np.std(nat, axis=0).tolist(),
        "natural_train_std": np.std(train_nat, axis=0).tolist(),
        "natural_train_robust_std": (ROBUST_SIGMA * np.median(np.abs(train_nat - np.median(train_nat, axis=0)),
                                                              axis=0)).tolist(),
        "planted_test_std": np.std(planted, axis=0).tolist(),
        # log(T*') - log(T*) against log(T*' T*^-1): equal to first order (BCH); the translation differs most
        # on the windows of gross VO failures, whose natural target is large
        "max_abs_difference_from_planted_part": {"translation": float(np.abs(planted - part)[:, :3].max()),
                                                 "rotation": float(np.abs(planted - part)[:, 3:].max())},
        "psi_std_rad": float(scale_rad * np.std(z)),
    }

    # the plant's segment error on the exact trajectory, at the window ends and at full rate
    plant_seg = {"window_ends": _segments(gt_nat, d.gt, test_dp), "full_rate": _segments(gt_nat, d.gt, None)}
    pipeline_base = {"svo_vs_natural": {"window_ends": _segments(d.vo, gt_nat, test_dp),
                                        "full_rate": _segments(d.vo, gt_nat, None)},
                     "svo_vs_planted": {"window_ends": _segments(d.vo, d.gt, test_dp),
                                        "full_rate": _segments(d.vo, d.gt, None)}}

    def plant_removed(xi_plant, sv, sc) -> dict:
        fused = fuse_trajectory(gt_nat, xi_plant, test_dp, sv, sc)
        return {"window_ends": _removed(plant_seg["window_ends"], _segments(fused, d.gt, test_dp)),
                "full_rate": _removed(plant_seg["full_rate"], _segments(fused, d.gt, None))}

    results, scatter, budget = {}, {}, {}
    frames = {test: d.frames}
    for name in correctors:
        model, loss = CORRECTORS[name]
        config = experiment.train_config(model, loss, exp, camera=camera, epochs=epochs, seed=seed, scale=scale,
                                         max_samples=max_samples, trim=trim)
        if lr is not None and model not in BLIND:
            config = dataclasses.replace(config, lr=float(lr))
        path = experiment.corrector_path(proot, fold, config)
        state = experiment.corrector_state(path)
        t0 = time.perf_counter()
        say(f"positive control: {name} ({model}, {loss}): {'reused' if state == 'final' else 'training'}")
        experiment.trained_corrector(proot, fold, config, progress=say)
        seconds = time.perf_counter() - t0
        c = load_corrector(path)
        torch.manual_seed(seed)
        xi = c.predict(planted_s, frames if c.sees_images else None)
        pred = xi - nat
        sv, sc = fusion_covariances(c, d, "training")
        entry = {"model": model, "loss": loss, "target": c.target, "sees_images": c.sees_images,
                 "path": str(path), "trained": state != "final", "seconds": round(seconds, 1),
                 "r2": _r2_all(pred, planted)}
        axes = [k for k in PLANT_AXES if k in TARGET_AXES[c.target]]  # a rotation or yaw network outputs no rho
        g = plant_gains(pred, planted, axes)
        entry["gain"] = {PLANT_AXES[k]: _f(v) for k, v in g.items()}
        entry["segment"] = plant_removed(aligned(g, planted), sv, sc)
        corrected = correct_sequence(c, d, test_dp, "posegraph", "training")[0]
        entry["pipeline"] = {"corrected_vs_planted": {"window_ends": _segments(corrected, d.gt, test_dp),
                                                      "full_rate": _segments(corrected, d.gt, None)}}
        if c.sees_images:
            xs = c.predict(planted_s, frames, shuffle_images=np.random.default_rng(seed))
            entry["r2_shuffled"] = _r2_all(xs - nat, planted)
            gs = plant_gains(xs - nat, planted, axes)
            entry["gain_shuffled"] = {PLANT_AXES[k]: _f(v) for k, v in gs.items()}
            entry["segment_shuffled"] = plant_removed(aligned(gs, planted), sv, sc)
            entry["best_epoch"] = int(c.payload.get("best_epoch", -1))
            entry["history"] = [{k: (None if v is None else float(v)) for k, v in h.items()}
                                for h in c.payload.get("history", [])]
            scatter[name] = {"predicted_yaw": pred[:, YAW].tolist(), "shuffled_yaw": (xs - nat)[:, YAW].tolist()}
        else:
            entry["r2_shuffled"] = None
            entry["gain_shuffled"] = None
            entry["segment_shuffled"] = None
            scatter[name] = {"predicted_yaw": pred[:, YAW].tolist(), "shuffled_yaw": None}
        if not budget and model not in BLIND:
            budget = dict(epochs=config.epochs, max_samples_per_epoch=config.max_samples_per_epoch,
                          preset=config.preset, batch_size=config.resolved_batch_size(), lr=config.resolved_lr(),
                          dps=list(config.dps), val_dp=config.resolved_val_dp(), seed=seed, scale=scale, trim=trim)
        results[name] = entry
        say(f"positive control: {name}: R^2 yaw {entry['r2']['yaw']:.3f}"
            + ("" if entry["r2_shuffled"] is None else f", shuffled {entry['r2_shuffled']['yaw']:.3f}")
            + f" ({seconds:.0f} s)")

    # the exact correction, fused the same way (Sigma_c: the linear corrector's / 1e4, as the paper's truth rows)
    ref = next((results[k] for k in ("linear", "constant") if k in results), next(iter(results.values())))
    sv, sc = fusion_covariances(load_corrector(ref["path"]), d, "training")
    truth = {kind: plant_removed(aligned({k: 1.0 for k in PLANT_AXES if k in TARGET_AXES[kind]}, planted),
                                 sv, sc / TRUTH_SIGMA_C_SCALE) for kind in TARGET_AXES}
    return {
        "kind": KIND, "version": VERSION, "root": str(root), "planted_root": str(proot), "scale_rad": float(scale_rad),
        "camera": camera, "exp": exp, "dp": test_dp,
        "fold": {"train": train, "val": val, "test": [test]},
        "n_test_windows": int(len(planted_s)), "budget": budget,
        "components": {k: list(COMPONENTS[k]) for k in SCORED},
        "segment_step": SEGMENT_STEP,
        "spread": spread, "ceiling": ceiling,
        "segment": {"plant_adds": plant_seg, "truth_removed": truth},
        "pipeline": pipeline_base,
        "correctors": results,
        "scatter": {"planted_yaw": planted[:, YAW].tolist(), **scatter},
        "seconds": {"plant": round(t_plant, 1), "load": round(t_load, 1),
                    "total": round(time.perf_counter() - t_start, 1)},
        "load_average": {"before": [round(x, 2) for x in load_before],
                         "after": [round(x, 2) for x in os.getloadavg()]},
    }


# --------------------------------------------------------------------------- the figure
#: What the control must show (asserted in chapter 7): each network's held-out R^2 of the planted yaw, the
#: share of the plant's segment error it removes (at least half: on world seeds 2018, 3 and 11 at 8 epochs the
#: least share was 82, 64 and 71 %), and the R^2 at most for controls that must fail.
CONTROL_NETWORKS = tuple(TARGET_AXES)                                               # pose, rotation, yaw
CONTROL_BLIND = tuple(c for c in DEFAULT_CORRECTORS if c not in TARGET_AXES)      # constant, linear
MIN_R2, MIN_REMOVED_PCT, MAX_CONTROL_R2 = 0.8, 50.0, 0.1


def failed_checks(result: dict) -> list[str]:
    """The checks of a :func:`run` result that fail (empty when the control holds): every network learns the
    plant (R^2 >= MIN_R2, at least MIN_REMOVED_PCT of its segment error removed, best epoch after 0) and its
    shuffled quads do not (R^2 <= MAX_CONTROL_R2); neither do the blind corrections."""
    failed = []
    for name in CONTROL_NETWORKS:
        c = result["correctors"][name]
        if c["r2"]["yaw"] < MIN_R2:
            failed.append(f"{name}: R^2 {c['r2']['yaw']:.3f} < {MIN_R2}")
        if c["r2_shuffled"]["yaw"] > MAX_CONTROL_R2:
            failed.append(f"{name}: shuffled R^2 {c['r2_shuffled']['yaw']:.3f} > {MAX_CONTROL_R2}")
        if min(c["segment"]["window_ends"].values()) < MIN_REMOVED_PCT:
            failed.append(f"{name}: removed {c['segment']['window_ends']} < {MIN_REMOVED_PCT:.0f} %")
        if c["best_epoch"] == 0:
            failed.append(f"{name}: best epoch 0")
    for name in CONTROL_BLIND:
        if result["correctors"][name]["r2"]["yaw"] > MAX_CONTROL_R2:
            failed.append(f"{name}: R^2 {result['correctors'][name]['r2']['yaw']:.3f} > {MAX_CONTROL_R2}")
    return failed


def predicted_vs_planted_figure(result: dict, title: str | None = None):
    """One panel per corrector of :func:`run`'s ``result``: its predicted planted yaw (``phi_y`` of ``xi``
    minus the natural target, mrad) against the planted yaw, with the shuffled quads' predictions (grey),
    the identity line and the R^2 of both in the title."""
    import matplotlib.pyplot as plt

    names = list(result["correctors"])
    planted = 1e3 * np.asarray(result["scatter"]["planted_yaw"])
    lim = 1.1 * float(np.abs(planted).max()) if planted.size else 1.0
    cols = min(len(names), 3)
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.8 * rows), squeeze=False)
    for ax in axes.flat[len(names):]:
        ax.axis("off")
    for ax, name in zip(axes.flat, names):
        entry, s = result["correctors"][name], result["scatter"][name]
        if s.get("shuffled_yaw") is not None:
            ax.scatter(planted, 1e3 * np.asarray(s["shuffled_yaw"]), s=6, color="0.65", label="shuffled quads")
        ax.scatter(planted, 1e3 * np.asarray(s["predicted_yaw"]), s=6, color="C0", label="prediction")
        ax.plot([-lim, lim], [-lim, lim], "k-", lw=0.8, label="identity")
        ax.set(xlim=(-lim, lim), ylim=(-lim, lim), xlabel="planted yaw (mrad)", ylabel="predicted yaw (mrad)")
        ax.set_aspect("equal")
        r2 = entry["r2"]["yaw"]
        text = f"{name}: $R^2$ {r2:.2f}" if r2 is not None else name
        if entry.get("r2_shuffled"):
            text += f", shuffled {entry['r2_shuffled']['yaw']:.2f}"
        ax.set_title(text, fontsize=10)
    axes.flat[0].legend(fontsize=8, loc="upper left")
    fig.suptitle(title or (f"Planted yaw on the held-out drive {result['fold']['test'][0]} "
                           f"({result['n_test_windows']} windows of dp {result['dp']}, "
                           f"scale {1e3 * result['scale_rad']:g} mrad)"))
    fig.tight_layout()
    return fig
