"""The shuffled-images control on a test drive (chapter 9.5, claim 7; ``benchmarks/fold_targets.py``).

Each corrector of an experiment's fold corrects the fold's test drive, fused by the pose graph
(eqs. 21-25) as the tables are; a corrector that sees images does it again with its image quads
shuffled among the windows (each window shown another window's images). A network that reads its
images loses its gain when shuffled; one that learned what every window shares keeps it.
"""

from __future__ import annotations

import numpy as np

COLUMNS = ("seg_trans_pct", "seg_rot_millideg_per_m")


def drive_shares(exp: str, root, fold, camera: str, names, shuffle_seed: int = 0, progress=print) -> dict:
    """``{name: {"own": [t, r], "shuffled": [t, r] or None, "best_epoch": int or None}}``: the share (%) of
    the S-VO's segment errors (eq. 32, translation and rotation) that corrector ``name`` (a key of
    :data:`dpclite.paper.CORRECTORS`, the model ``paper`` trains for ``exp`` and ``fold``) removes on
    ``fold``'s first test drive, fused; with its quads shuffled (``numpy.random.default_rng(shuffle_seed)``)
    and its best validation epoch for a corrector that sees images. Models come from the model cache
    (trained at the current budget when missing)."""
    from dpclite import experiment
    from dpclite.evaluation.metrics import evaluate_trajectory
    from dpclite.evaluation.tables import removed_pct
    from dpclite.learning.correct import correct_sequence, load_corrector
    from dpclite.learning.dataset import load_sequences
    from dpclite.learning.dpcnet import PRESETS
    from dpclite.paper import CORRECTORS

    dp = experiment.DP[exp][1]
    (data,) = load_sequences(root, [fold.test[0]], camera, PRESETS[experiment.network_preset()].input_size,
                             progress=False)
    base = evaluate_trajectory(data.vo, data.gt)

    def shares(corrector, shuffle_images=None) -> list[float]:
        err = evaluate_trajectory(correct_sequence(corrector, data, dp, "posegraph", shuffle_images=shuffle_images)[0],
                                  data.gt)
        return [removed_pct(base[k], err[k]) for k in COLUMNS]

    out = {}
    for name in names:
        config = experiment.train_config(*CORRECTORS[name], exp, camera=camera)
        corrector = load_corrector(experiment.trained_corrector(root, fold, config, progress=progress))
        sees = corrector.sees_images
        out[name] = {"own": shares(corrector),
                     "shuffled": shares(corrector, np.random.default_rng(shuffle_seed)) if sees else None,
                     "best_epoch": int(corrector.payload["best_epoch"]) if sees else None}
    return out
