"""``python -m dpclite paper``: the paper's two experiments in one command (Tables I-II, figures 5-7).

For each experiment of :mod:`dpclite.experiment` (``plain``: the dataset; ``distorted``: its
radially distorted copy, eq. 29) and each of its folds (one per test sequence, ``--test``;
:func:`dpclite.experiment.folds`):

1. the S-VO and the network's resized frames of every sequence (cached by ``load_sequence``);
2. the correctors, trained on the fold's training sequences at the experiment's dp (3 4 5,
   or 2 3 4 distorted) and kept at the best validation epoch: the blind ``constant`` and
   ``linear`` ones (refitted, they take a second) and DPC-Net with the pose (SE(3), eqs. 2-3),
   rotation (SO(3), eqs. 17-18) and yaw losses, and ``dpcnet-residual`` (beyond the paper: the linear
   correction plus what the images add, chapter 7), with the chapters' budget
   (:func:`dpclite.experiment.train_config`). Models live in the cache the chapters share
   (``data/models/``, :func:`dpclite.experiment.trained_corrector`): one of the same
   configuration trained on data of the same content is reused, an interrupted one resumed;
3. the correction of each test sequence at the test dp (4, or 3 distorted), fused by the
   pose graph (eqs. 21-25) and unfused (replacement scheme), and the same with the
   ground-truth corrections (``xi = log(T*)``, eq. 1: a perfect corrector). Their Sigma_c is
   the linear corrector's residual covariance on the validation sequence divided by
   :data:`TRUTH_SIGMA_C_SCALE` (1e4): trusted far more than any learned corrector, yet
   finite, so the pose graph stays well conditioned and the VO still shapes the frames
   inside each window. Sigma_v (eq. 23): the VO's own covariances (``--sigma-v vo``) or the
   spread of its errors on the training sequences (``--sigma-v training``);
4. scoring (m-ATE eq. 30, c-ATE eq. 31, segment errors eq. 32 with the KITTI devkit's
   segment starts every 10 frames), ``table1.md``, ``table2.md``, ``tables.json``, ``removed.md``,
   ``figure5.png`` - ``figure7.png`` and ``README.md`` (machine, stage times, command).

A progress line per stage goes to stderr. Bad input raises ValueError/OSError (one line,
exit code 2 from ``python -m dpclite``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shlex
import sys
import time
from pathlib import Path

from dpclite import experiment, paths
from dpclite.cli import require_positive, require_trim
from dpclite.learning.baselines import BLIND

# name -> (TrainConfig.model, TrainConfig.loss)
CORRECTORS = {"constant": ("constant", "se3"), "linear": ("linear", "se3"), "pose": ("dpcnet", "se3"),
              "rotation": ("dpcnet", "so3"), "yaw": ("dpcnet", "yaw"), "residual": ("dpcnet-residual", "se3")}
FUSES = ("posegraph", "none")
TRUTH_SIGMA_C_SCALE = 1e4  # Sigma_c of the ground-truth corrections: the linear model's / 1e4 (chapter 8: /100 still lets the chained VO edges pull the fused end away)
TABLES = {"plain": "table1", "distorted": "table2"}
METRIC_KEYS = ("m_ate_trans_m", "m_ate_rot_deg", "seg_trans_pct", "seg_rot_millideg_per_m", "c_ate_trans_m",
               "c_ate_rot_deg", "n_segments", "seg_step")


class Stages:
    """Times each stage, prints one line per stage on stderr and keeps them for README.md."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.done: list[tuple[str, str, float]] = []

    def run(self, stage: str, what: str, fn):
        t0 = time.perf_counter()
        result = fn()
        dt = time.perf_counter() - t0
        self.done.append((stage, what, dt))
        print(f"paper: {stage}: {what} ({dt:.1f} s)", file=self.stream, flush=True)
        return result


# --------------------------------------------------------------------------- data
def _dataset(kitti: Path | None, scale: str) -> tuple[Path, str]:
    if kitti is None:
        return experiment.synthetic_root(scale), f"the synthetic {experiment.PRESET}-preset world ({scale} scale)"
    kitti = Path(kitti).expanduser()
    if not (kitti / "sequences").is_dir():
        raise FileNotFoundError(f"--kitti {kitti}: expected a KITTI odometry root holding sequences/ and poses/")
    return kitti, f"the KITTI-layout dataset {kitti}"


def _camera(root: Path, wanted: str | None, log: Stages) -> str:
    """``wanted``; by default (None) colour when every sequence of ``root`` has colour images, else gray
    (said on stderr, as is a requested colour that some sequence lacks, which falls back to gray)."""
    available = experiment.camera(root)
    if available == "gray" and wanted != "gray":
        print(f"paper: {root}: not every sequence has colour images: the networks use the gray pair (--camera gray)",
              file=log.stream, flush=True)
        return "gray"
    return wanted or available


def _config(name: str, exp: str, args, camera: str, trim: float | None = None, seed: int | None = None):
    model, loss = CORRECTORS[name]
    return experiment.train_config(model, loss, exp, camera=camera, epochs=args.epochs,
                                   seed=args.seed if seed is None else seed, scale=args.scale, augment=args.augment,
                                   max_samples=args.max_samples, trim=trim)


def _trained(name: str, exp: str, args, camera: str, root: Path, fold, log: "Stages", trim: float | None):
    """The corrector ``name`` (:func:`_corrector`); a network with ``--ensemble N`` > 1: the
    :class:`dpclite.learning.ensemble.EnsembleCorrector` of the networks trained with seeds
    ``--seed`` ... ``--seed + N - 1`` (each from the model cache, so a ``--seed S`` run's models are reused)."""
    n = args.ensemble
    if n == 1 or CORRECTORS[name][0] in BLIND:  # least squares have no seed
        return _corrector(name, _config(name, exp, args, camera, trim=trim), root, fold, log)
    from dpclite.learning.ensemble import EnsembleCorrector

    found = [_corrector(name, _config(name, exp, args, camera, trim=trim, seed=args.seed + j), root, fold, log)
             for j in range(n)]
    return (EnsembleCorrector([c for c, _ in found]),
            f"ensemble of {n} (seeds {args.seed}-{args.seed + n - 1}): " + "; ".join(w for _, w in found))


def _trim_text(k: float | None) -> str:
    return "none" if k is None else f"{k:g}"


def parse_trim_choices(values) -> list[float | None]:
    """``--trim-choices`` as given (``none`` or a positive K each, at least two different ones) -> the
    screens to choose among; a one-line ValueError naming the flag otherwise."""
    out = []
    for v in values:
        if str(v).lower() == "none":
            out.append(None)
            continue
        try:
            k = float(v)
        except ValueError:
            raise ValueError(f"--trim-choices: {v!r} is neither 'none' nor a number") from None
        if not (math.isfinite(k) and k > 0):
            raise ValueError(f"--trim-choices: {v} is not a positive number of robust standard deviations")
        out.append(k)
    if len(set(out)) != len(out) or len(out) < 2:
        raise ValueError(f"--trim-choices: give two or more different screens (none or K), got {' '.join(map(str, values))}")
    return out


def best_choice(shares: dict):
    """The key of ``shares`` (``{choice: (translation, rotation) % of the segment error removed}``) with
    the largest mean of the two; NaN counts as the worst; ties go to the first."""
    def mean(v):
        m = 0.5 * (v[0] + v[1])
        return m if math.isfinite(m) else -math.inf
    return max(shares, key=lambda k: mean(shares[k]))  # max keeps the first of equal ones


def _validation_judge(val, test_dp: int, sigma_v: str):
    """``corrector -> (translation, rotation) % of the segment error its fused correction removes`` on
    the validation sequence ``val`` (its S-VO scored once)."""
    from dpclite.evaluation.metrics import evaluate_trajectory
    from dpclite.evaluation.tables import removed_pct
    from dpclite.learning.correct import correct_sequence

    keys = ("seg_trans_pct", "seg_rot_millideg_per_m")
    base = evaluate_trajectory(val.vo, val.gt)
    mode = _sigma_v_mode(val, sigma_v)

    def judge(corrector) -> tuple[float, float]:
        ev = evaluate_trajectory(correct_sequence(corrector, val, test_dp, "posegraph", mode)[0], val.gt)
        return tuple(removed_pct(base[m], ev[m]) for m in keys)
    return judge


def _chosen_corrector(name: str, exp: str, args, camera: str, root: Path, fold, judge, log: Stages, chosen: dict):
    """The corrector ``name`` trained with each screen of ``args.trim_choices``, the one whose fused
    correction of the fold's validation sequence removes the most segment error (``judge``:
    :func:`_validation_judge`; :func:`best_choice`); never a test sequence.
    ``chosen[(exp, test, name)]`` records the choice and what each removed."""
    found, shares = {}, {}
    for k in args.trim_choices:
        found[k] = _trained(name, exp, args, camera, root, fold, log, trim=k)
        shares[k] = log.run("choose", f"{exp}, {name} with --trim {_trim_text(k)} on validation {fold.val}",
                            lambda c=found[k][0]: judge(c))
    k = best_choice(shares)
    chosen[(exp, "-".join(fold.test), name)] = (k, shares)
    corrector, what = found[k]
    return corrector, f"--trim {_trim_text(k)} chosen on validation {fold.val}: {what}"


def _corrector(name: str, config, root: Path, fold, log: Stages):
    """The corrector ``name`` from the model cache the chapters share (``data/models/``): reused when a
    model of the same configuration was trained on data of the same content, resumed when one was
    interrupted, trained (or, for the blind ones, fitted in a second) otherwise."""
    from dpclite.learning.correct import load_corrector

    path = experiment.corrector_path(root, fold, config)
    state = experiment.corrector_state(path)
    blind = config.model in BLIND
    if state == "final":
        corrector = log.run("train", f"{path}: {name} reused (same config and data)", lambda: load_corrector(path))
        done = "reused"
    else:
        done = "fitted" if blind else ("resumed" if state == "interrupted" else "trained")
        quiet = lambda m: None  # noqa: E731  (the stage line says what happened)
        what = f"{name} {done}" + ("" if blind else f" ({config.epochs} epochs)")
        log.run("train", f"{path}: {what}", lambda: experiment.trained_corrector(root, fold, config, progress=quiet))
        corrector = load_corrector(path)
    best = "" if blind else f" (best epoch {corrector.payload['best_epoch']} of {config.epochs})"
    return corrector, f"{done}{best}: {path}"


# --------------------------------------------------------------------------- one experiment
def _sigma_v_mode(data, wanted: str) -> str:
    """``wanted``, or ``training`` when the VO gave no covariances."""
    return "training" if wanted == "training" or data.vo_covariances is None else "vo"


def run_experiment(exp: str, root: Path, folds, args, log: Stages, status: dict, chosen: dict) -> dict:
    """Every fold of ``exp`` (``folds``: :func:`dpclite.experiment.folds`, the same sequence ids in both
    experiments): ``{seq_id: {"gt", "length_m", "trajectories": {row_key: poses}}}``. With
    ``args.trim_choices`` each corrector's screen is chosen on the fold's validation sequence
    (:func:`_chosen_corrector`, recorded in ``chosen``)."""
    from dpclite.learning.correct import apply_corrections, correct_sequence, fusion_covariances
    from dpclite.learning.dataset import load_sequences
    from dpclite.learning.dpcnet import PRESETS
    from dpclite.geometry.trajectory import trajectory_distances

    test_dp = experiment.DP[exp][1]
    camera = args.camera  # resolved once by main (_camera): the distorted copy has the same cameras
    size = PRESETS[args.preset].input_size
    out = {}
    for fold in folds:
        fold_name = "test-" + "-".join(fold.test)
        # every sequence of the fold at once, so that the S-VO runs not yet cached run side by side (training
        # then reads them from the cache); the experiment keeps the test sequences
        every = list(fold.train) + [fold.val] + [s for s in fold.test if s not in fold.train and s != fold.val]
        keep = set(fold.test) | ({fold.val} if args.trim_choices else set())  # validation: to choose the screen
        data = log.run("vo", f"{exp}, fold {fold_name}: S-VO and {camera} frames of {', '.join(every)} (cached)",
                       lambda: {d.seq_id: d for d in load_sequences(root, every, camera, size, progress=False)
                                if d.seq_id in keep})
        models = {}
        judge = _validation_judge(data[fold.val], test_dp, args.sigma_v) if args.trim_choices else None
        for name in CORRECTORS:
            if args.trim_choices:
                models[name], status[f"{exp}/{fold_name}/{name}"] = _chosen_corrector(
                    name, exp, args, camera, root, fold, judge, log, chosen)
            else:
                models[name], status[f"{exp}/{fold_name}/{name}"] = _trained(
                    name, exp, args, camera, root, fold, log, trim=args.trim)
        for seq_id in fold.test:
            d = data[seq_id]
            mode = _sigma_v_mode(d, args.sigma_v)

            def correct_all():
                traj = {"svo": d.vo}
                for name, corrector in models.items():
                    for fuse in FUSES:
                        traj[f"{name}/{fuse}"] = correct_sequence(corrector, d, test_dp, fuse, mode)[0]
                samples = d.samples((test_dp,), "nonoverlapping")
                sv, sc = fusion_covariances(models["linear"], d, mode)
                for fuse in FUSES:
                    traj[f"truth/{fuse}"] = apply_corrections(d.vo, test_dp, samples.xi_target, fuse,
                                                              sv, sc / TRUTH_SIGMA_C_SCALE)
                return traj

            traj = log.run("correct", f"{exp}, sequence {seq_id}: {len(models)} correctors and the ground truth, "
                                      f"fused and unfused (dp {test_dp}, Sigma_v {mode})", correct_all)
            out[seq_id] = {"gt": d.gt, "length_m": float(trajectory_distances(d.gt)[-1]), "trajectories": traj}
    return out


def score(results: dict, log: Stages) -> dict:
    """``{seq_id: {row_key: metrics}}`` (eqs. 30-32; devkit segment starts)."""
    from dpclite.evaluation.metrics import evaluate_trajectory

    def run():
        def metrics(est, gt):
            res = evaluate_trajectory(est, gt)
            return {m: res[m] for m in METRIC_KEYS}
        return {seq: {k: metrics(p, r["gt"]) for k, p in r["trajectories"].items()} for seq, r in results.items()}
    return log.run("score", f"{sum(len(r['trajectories']) for r in results.values())} trajectories", run)


def build_tables(scores: dict, results: dict, kitti: bool, epochs: int) -> dict:
    from dpclite.evaluation.metrics import DEFAULT_LENGTHS, DEFAULT_STEP

    tables = {}
    lengths = f"{DEFAULT_LENGTHS[0]:g}-{DEFAULT_LENGTHS[-1]:g} m"
    for exp, key in TABLES.items():
        if exp not in scores:
            continue
        dps, test_dp = experiment.DP[exp]
        seqs = {}
        for seq_id, rows in scores[exp].items():
            rows = dict(rows)
            if exp == "distorted" and seq_id in scores.get("plain", {}):
                rows = {"svo": rows.pop("svo"), "svo-undistorted": scores["plain"][seq_id]["svo"], **rows}
            label = f"{seq_id}-distorted" if exp == "distorted" else seq_id
            seqs[seq_id] = {"label": label, "length_m": results[exp][seq_id]["length_m"], "rows": rows}
        what = "without distortion" if exp == "plain" else "on radially distorted images (eq. 29)"
        caption = (f"m-ATE (eq. 30) and mean segment errors (eq. 32) of the S-VO with and without corrections, "
                   f"{what}. Correctors trained with dp {' '.join(map(str, dps))} for {epochs} epoch(s) (best "
                   f"validation epoch kept), tested with non-overlapping windows of dp {test_dp}. Segment errors: "
                   f"KITTI devkit convention (a segment starts every {DEFAULT_STEP} frames, lengths {lengths}, "
                   f"errors divided by the nominal length), the mean over lengths of the per-length means; "
                   f"— where no segment fits.")
        tables[key] = {"title": f"Table {'I' if key == 'table1' else 'II'} (this run)", "caption": caption,
                       "experiment": exp, "kitti": kitti, "seg_step": DEFAULT_STEP, "sequences": seqs}
    return tables


def figures(results: dict, tables_doc: dict, out: Path, log: Stages) -> list[Path]:
    """Figures 5-7 and the shares removed, written as PNGs under ``out`` and closed (drawn
    :func:`dpclite.plotting.off_screen`, so a notebook that calls :func:`run` still shows its own figures)."""
    from dpclite.evaluation import plots
    from dpclite.plotting import off_screen, use_course_style

    use_course_style()
    show = {"svo": "S-VO", "linear/posegraph": "S-VO + linear", "pose/posegraph": "S-VO + DPC-Net pose",
            "rotation/posegraph": "S-VO + DPC-Net rotation", "yaw/posegraph": "S-VO + DPC-Net yaw",
            "residual/posegraph": "S-VO + DPC-Net residual"}

    def pick(exp, keys, extra=None):
        est = {s: {label: r["trajectories"][k] for k, label in keys.items()} for s, r in results[exp].items()}
        for s in est:
            if extra:
                est[s] = {**extra(s), **est[s]}
        return {s: r["gt"] for s, r in results[exp].items()}, est

    def draw():
        written = []
        if "plain" in results:
            gt, est = pick("plain", show)
            written.append(plots.save(plots.error_figure(gt, est, "Figure 5: c-ATE and mean segment errors"),
                                      out / "figure5.png"))
            top = {k: v for k, v in show.items() if k != "linear/posegraph"}
            gt, est = pick("plain", top)
            written.append(plots.save(plots.topdown_figure(gt, est, "Figure 6: top-down (x-z) projections"),
                                      out / "figure6.png"))
        if "distorted" in results:
            undistorted = (lambda s: {"S-VO, undistorted images": results["plain"][s]["trajectories"]["svo"]}
                           if s in results.get("plain", {}) else {})
            gt, est = pick("distorted", show, undistorted)
            written.append(plots.save(plots.error_figure(gt, est, "Figure 7: c-ATE and mean segment errors, "
                                                                  "distorted images"), out / "figure7.png"))
        written.append(plots.save(plots.removed_figure(tables_doc), out / "removed.png"))
        return written

    with off_screen():
        return log.run("figures", "figures 5-7 and the shares removed", draw)


# --------------------------------------------------------------------------- README
def machine_description() -> str:
    """CPU, cores, Python, torch and the GPU (when one is used)."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    except OSError:
        pass
    import torch

    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "none (CPU)"
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{platform.node()}: {cpu}, {os.cpu_count()} logical CPUs, {platform.system()} {platform.release()}, "
            f"Python {platform.python_version()}, torch {torch.__version__} ({torch.get_num_threads()} threads), "
            f"GPU {gpu}, load average at the end {load:.2f}")


def command(args) -> str:
    parts = ["python", "-m", "dpclite", "paper", "--scale", args.scale, "--out", str(args.out),
             "--epochs", str(args.epochs), "--camera", args.camera, "--sigma-v", args.sigma_v, "--seed", str(args.seed)]
    if args.world_seed is not None:
        parts += ["--world-seed", str(args.world_seed)]
    if args.ensemble != 1:
        parts += ["--ensemble", str(args.ensemble)]
    if args.augment != "none":
        parts += ["--augment", args.augment]
    if args.max_samples is not None:
        parts += ["--max-samples", str(args.max_samples)]
    if args.trim is not None:
        parts += ["--trim", _trim_text(args.trim)]
    if getattr(args, "trim_choices", None):
        parts += ["--trim-choices", *map(_trim_text, args.trim_choices)]
    if args.test:
        parts += ["--test", *args.test]
    if args.kitti is not None:
        parts += ["--kitti", str(args.kitti)]
    env = " ".join(f"{k}={shlex.quote(os.environ[k])}" for k in ("DPCLITE_DATA",) if os.environ.get(k))
    return (env + " " if env else "") + shlex.join(parts)


def _screen_sentence(args) -> str:
    """What README.md says of the gross-failure screen the correctors were trained with."""
    if args.trim_choices:
        return ("Each corrector's screen for the windows of gross VO failures was chosen per fold on the "
                f"validation sequence, among `--trim-choices {' '.join(map(_trim_text, args.trim_choices))}` "
                "(none: every window): the one whose fused correction removed the largest mean share of its "
                "translational and rotational segment error there (below).")
    if args.trim is None:
        return "Every corrector was trained on every training window (as the paper)."
    return (f"Every corrector was trained without the windows of gross VO failures (`--trim {_trim_text(args.trim)}`: "
            "targets more than that many robust standard deviations from the median).")


def _chosen_markdown(chosen: dict) -> list[str]:
    """README.md's table of the screens chosen on validation (none when nothing was chosen)."""
    if not chosen:
        return []
    rows = [f"| {e} | {t} | {n} | {_trim_text(k)} | "
            + "; ".join(f"{_trim_text(c)}: {v[0]:.0f} / {v[1]:.0f}" for c, v in shares.items()) + " |"
            for (e, t, n), (k, shares) in chosen.items()]
    return ["## Screen chosen on validation", "",
            "| experiment | test | corrector | chosen | % removed on validation (trans / rot) per screen |",
            "|---|---|---|---|---|", *rows, ""]


def readme(args, source: str, log: Stages, status: dict, total_s: float, folds, chosen: dict) -> str:
    per_stage: dict[str, float] = {}
    for stage, _, dt in log.done:
        per_stage[stage] = per_stage.get(stage, 0.0) + dt
    lines = ["# The paper's experiments (this run)", "",
             f"Made by `{command(args)}` (preset {args.preset}) on {source}.", "",
             f"- Machine: {machine_description()}", f"- Total: {total_s:.1f} s", "",
             "Outputs: `table1.md`, `table2.md`, `tables.json` (NaN as null), `removed.md` (the share of the S-VO's "
             "error each correction removed, beside the paper's; plotted in `removed.png`), `figure5.png`, `figure6.png`, "
             "`figure7.png`; the models are in the cache the chapters share (`data/models/`, listed below).", "",
             f"Ground-truth corrections (a perfect corrector, `xi = log(T*)`, eq. 1) are fused with Sigma_c = "
             f"the linear corrector's residual covariance on the validation sequence / {TRUTH_SIGMA_C_SCALE:g}. "
             f"Sigma_v of the pose graph (eq. 23): `--sigma-v {args.sigma_v}`, "
             + ("the VO's own covariance of every motion." if args.sigma_v == "vo" else
                "the spread of the VO's frame-to-frame errors on the training sequences.") + " "
             f"Networks' images: the {args.camera} pair. " + _screen_sentence(args)
             + ("" if args.ensemble == 1 else
                f" Every network row is the mean correction of {args.ensemble} networks trained with seeds "
                f"{args.seed}-{args.seed + args.ensemble - 1} (`--ensemble {args.ensemble}`; Sigma_c the mean of "
                "theirs)."), "",
             *_chosen_markdown(chosen),
             "## Folds", "", "| test | validation | training |", "|---|---|---|",
             *(f"| {', '.join(f.test)} | {f.val} | {', '.join(f.train)} |" for f in folds), "",
             "## Time per stage", "", "| stage | seconds |", "|---|---:|",
             *(f"| {s} | {t:.1f} |" for s, t in per_stage.items()), "",
             "## Every step", "", "| stage | what | seconds |", "|---|---|---:|",
             *(f"| {s} | {w} | {t:.1f} |" for s, w, t in log.done), "",
             "## Models", "", *(f"- {k}: {v}" for k, v in status.items()), ""]
    return "\n".join(lines)


# --------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scale", choices=paths.SCALES, default=None,
                        help="budget: small (default, $DPCLITE_SCALE) or full (paper: 30 epochs, the paper's network)")
    parser.add_argument("--kitti", type=Path, default=None, metavar="ROOT",
                        help="a KITTI odometry root (default $DPCLITE_KITTI; without either, the synthetic world)")
    parser.add_argument("--world-seed", type=int, default=None, metavar="N",
                        help="without --kitti: the synthetic world of this seed (default: the course's own; sets "
                             "DPCLITE_WORLD_SEED)")
    parser.add_argument("--out", type=Path, default=Path("results"), help="output folder (default results/)")
    parser.add_argument("--epochs", type=int, default=None,
                        help="training epochs (default: dpclite.experiment.EPOCHS, 4 small, 30 full, as the chapters)")
    parser.add_argument("--camera", choices=["colour", "gray"], default=None,
                        help="images the networks see (default: colour when every sequence has them, else gray)")
    parser.add_argument("--sigma-v", default="training", choices=["training", "vo"],
                        help="pose-graph VO covariances (eq. 23): the spread of the VO's errors on the training "
                             "sequences (default, as python -m dpclite correct) or the VO's own, which count pixel "
                             "noise only and make the pose graph ignore even perfect corrections on distorted images")
    parser.add_argument("--seed", type=int, default=0, help="training seed")
    parser.add_argument("--ensemble", type=int, default=1, metavar="N",
                        help="beyond the paper: every network row the mean correction of N networks trained with "
                             "seeds --seed ... --seed + N - 1 (each cached, so earlier --seed runs are reused; "
                             "default 1: one network, as the paper)")
    parser.add_argument("--augment", default="none", choices=["none", "mirror"],
                        help="networks' training augmentation (as python -m dpclite train; default none, the paper's)")
    parser.add_argument("--trim", type=float, default=None, metavar="K",
                        help="beyond the paper: every corrector trained without the windows of gross VO failures "
                             "(as python -m dpclite train --trim; default: every window, as the paper)")
    parser.add_argument("--trim-choices", nargs="+", default=None, metavar="K",
                        help="beyond the paper: train every corrector with each of these screens ('none' or K, as "
                             "--trim) and keep, per fold, the one that removes the most segment error on the "
                             "validation sequence (e.g. --trim-choices none 3)")
    parser.add_argument("--test", nargs="+", default=None, metavar="NN",
                        help="test sequences, each in its own fold (validation: on KITTI the next of the paper's "
                             "residential sequences, otherwise the sequence before; training the rest); 'all': every "
                             "sequence once. Default: 00 02 05 on KITTI (the paper's), the last sequence otherwise")
    parser.add_argument("--max-samples", type=int, default=None, metavar="N",
                        help="at most N training windows per epoch (a fresh random draw each epoch; default "
                             "dpclite.experiment.MAX_SAMPLES: 3000 small, all full)")


def main(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    args.scale = args.scale or paths.scale()
    paths.set_world_seed(args.world_seed)
    if args.epochs is None:
        args.epochs = experiment.EPOCHS[args.scale]
    require_positive("--epochs", args.epochs)
    require_positive("--max-samples", args.max_samples)
    require_positive("--ensemble", args.ensemble)
    require_trim(args.trim)
    if args.trim_choices is not None:
        if args.trim is not None:
            raise ValueError("--trim-choices chooses the screen; give it or --trim, not both")
        args.trim_choices = parse_trim_choices(args.trim_choices)
    if args.kitti is None and os.environ.get("DPCLITE_KITTI"):
        args.kitti = paths.kitti_root()
    args.preset = experiment.network_preset(args.scale)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out}: exists and is not a folder")
    log, status = Stages(), {}
    root, source = log.run("dataset", "the dataset", lambda: _dataset(args.kitti, args.scale))
    try:  # the folds, checked before anything is written
        folds = experiment.folds(root, args.test)
    except ValueError as e:
        if not args.test:
            raise
        raise ValueError(f"--test {' '.join(args.test)}: {e}") from None
    out.mkdir(parents=True, exist_ok=True)
    from dpclite.datasets.kitti import list_sequences

    kitti = args.kitti is not None and set(experiment.PAPER_SEQUENCES) <= set(list_sequences(root))
    args.camera = _camera(root, args.camera, log)  # one camera for both experiments
    roots = {"plain": root,
             "distorted": log.run("distort", f"the distorted copy of {root} (eq. 29, cached)",
                                  lambda: experiment.distorted_root(root))}
    chosen: dict = {}
    results = {exp: run_experiment(exp, r, folds, args, log, status, chosen) for exp, r in roots.items()}
    scores = {exp: score(r, log) for exp, r in results.items()}
    from dpclite.evaluation import tables as tab

    tables = build_tables(scores, results, kitti, args.epochs)

    doc = tab.tables_json(tables)
    doc_dict = json.loads(doc)  # what tables.json holds (NaN as null), for removed.md and the figures

    def write_tables():
        for key, table in tables.items():
            (out / f"{key}.md").write_text(tab.table_markdown(key, table))
        (out / "tables.json").write_text(doc)
        (out / "removed.md").write_text(tab.removed_markdown(doc_dict))
    log.run("tables", f"{', '.join(tables)} into {out}", write_tables)
    figures(results, doc_dict, out, log)
    (out / "README.md").write_text(readme(args, source, log, status, time.perf_counter() - t0, folds, chosen))
    print(f"paper: wrote {out}/table1.md, table2.md, tables.json, removed.md, figure5-7.png, removed.png and README.md "
          f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return 0


def run(out: Path | str = "results", **options) -> Path:
    """``python -m dpclite paper`` from Python (a chapter, a teacher's script): ``options`` are the
    command's flags with underscores (``scale``, ``kitti``, ``world_seed``, ``epochs``, ``camera``, ``sigma_v``,
    ``seed``, ``ensemble``, ``augment``, ``max_samples``, ``trim``, ``trim_choices``, ``test``); the output folder is returned."""
    parser = argparse.ArgumentParser(prog="dpclite paper")
    add_arguments(parser)
    args = parser.parse_args([])
    unknown = sorted(set(options) - set(vars(args)))
    if unknown:
        raise TypeError(f"paper.run: unknown option(s) {', '.join(unknown)}; known: {', '.join(sorted(vars(args)))}")
    vars(args).update(options, out=Path(out))
    main(args)
    return Path(out)

