"""Benchmark: dpclite's stereo VO against a plain OpenCV pipeline (GFTT + KLT + solvePnPRansac).

The course's targets, on the real KITTI excerpt, sequence 06, frames 0-50, gray cameras
0/1: at least as accurate as libviso2 (mean per-pair translation error 1.21 %, rotation
0.056 deg, end-point drift 1.05 % of the 59.9 m travelled, measured with the course's
metrics) and at most 40 ms per frame (stretch: libviso2's 21 ms), PNG decoding excluded (all images are decoded before the
clock starts). Sequence 01 is reported too (its gray pair has a known disparity quirk,
see the excerpt's README; nothing is tuned for it).

Run: ``python benchmarks/vo_bench.py [--repeats 3] [--sequences 06 01]``. Accuracy is
that of the first repeat (both pipelines are deterministic); times are the median over
every frame of every repeat. Other jobs share the 2-core course machine: times are noisy.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import cv2
import numpy as np

from machine_info import cpu_name

from dpclite.datasets.kitti import Sequence
from dpclite.evaluation.evaluate import evaluate_vo
from dpclite.geometry.trajectory import poses_from_relative
from dpclite.odometry.stereo_camera import StereoCamera
from dpclite.odometry.vo import StereoVO, VOParams, VOResult
from dpclite.paths import kitti_excerpt_dir

# reference numbers on 06 frames 0-50 (the course's metrics; not re-run by this script)
LIBVISO2 = dict(trans_pct=1.21, rot_deg=0.056, drift_pct=1.05, ms=21.0)
OPENCV_REFERENCE = dict(trans_pct=1.44, rot_deg=0.044, drift_pct=1.31, ms=57.0)  # a plain OpenCV pipeline


class OpenCVBaseline:
    """The plain pipeline: GFTT on left_t, KLT left_t -> right_t (same row), triangulate,
    KLT left_t -> left_t+1 with a forward-backward check, ``cv2.solvePnPRansac`` (then its
    iterative refinement on the inliers). Returns ``T_{i-1,i}`` per frame."""

    def __init__(self, cam: StereoCamera):
        self.cam = cam
        self.prev = None
        self.K = cam.K
        self.lk = dict(winSize=(15, 15), maxLevel=3,
                       criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01))

    def step(self, left, right) -> np.ndarray:
        prev, self.prev = self.prev, (left, right)
        if prev is None:
            return np.eye(4)
        L0, R0 = prev
        p0 = cv2.goodFeaturesToTrack(L0, 1000, 0.01, 10)
        if p0 is None:
            return np.eye(4)
        p0 = p0.reshape(-1, 1, 2).astype(np.float32)
        pr, st, _ = cv2.calcOpticalFlowPyrLK(L0, R0, p0, None, **self.lk)
        d = p0[:, 0, 0] - pr[:, 0, 0]
        ok = (st[:, 0] == 1) & (np.abs(pr[:, 0, 1] - p0[:, 0, 1]) < 1.0) & (d > 0.5)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(L0, left, p0, None, **self.lk)
        pb, st2, _ = cv2.calcOpticalFlowPyrLK(left, L0, p1, None, **self.lk)
        ok &= (st1[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm((pb - p0)[:, 0], axis=1) < 1.0)
        if ok.sum() < 6:
            return np.eye(4)
        y0 = np.column_stack([p0[ok, 0, 0], p0[ok, 0, 1], pr[ok, 0, 0]])
        P = self.cam.triangulate(y0)
        found, rvec, tvec, inl = cv2.solvePnPRansac(P, p1[ok, 0].astype(np.float64), self.K, None,
                                                    iterationsCount=200, reprojectionError=1.0, confidence=0.999)
        if not found or inl is None or len(inl) < 6:
            return np.eye(4)
        inl = inl[:, 0]
        _, rvec, tvec = cv2.solvePnP(P[inl], p1[ok, 0][inl].astype(np.float64), self.K, None, rvec, tvec,
                                     useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
        T = np.eye(4)  # T_{t+1,t}
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec[:, 0]
        return np.linalg.inv(T)


def run_pipeline(make, images, frames, camera) -> tuple[VOResult, list[float]]:
    est = make()
    relative, stats, ms = [], [], []
    for L, R in images:
        t0 = time.perf_counter()
        out = est.step(L, R)
        ms.append((time.perf_counter() - t0) * 1e3)
        relative.append(out["relative"] if isinstance(out, dict) else out)
        stats.append(out if isinstance(out, dict) else dict(status="ok"))
    return VOResult(poses_from_relative(relative[1:]), stats, frames, camera), ms[1:]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--sequences", nargs="+", default=["06", "01"])
    parser.add_argument("--frames", default="0:51")
    args = parser.parse_args()
    root = kitti_excerpt_dir()
    if root is None:
        print("the KITTI excerpt is not linked at data/kitti_excerpt: nothing to benchmark")
        return
    a, b = (int(x) for x in args.frames.split(":"))
    cv2.setNumThreads(max(1, min(2, os.cpu_count() or 1)))
    print(f"machine: {cpu_name()}, {os.cpu_count()} cores, OpenCV {cv2.__version__} ({cv2.getNumThreads()} threads), "
          f"load average at start {os.getloadavg()[0]:.2f} (other jobs share this machine: times are noisy)")
    print(f"frames {a}:{b}, gray cameras 0/1, {args.repeats} repeat(s); ms/frame = median over frames, PNG decoding excluded")
    header = f"{'seq':>3} {'pipeline':<22} {'trans %':>8} {'rot deg':>8} {'drift %':>8} {'ms/frame':>9} {'flagged':>8}"
    for sid in args.sequences:
        seq = Sequence(root, sid)
        bb = min(b, seq.frames_available(0))
        images = [seq.stereo_pair(i, "gray") for i in range(a, bb)]  # decoded before timing
        cam = StereoCamera.from_sequence(seq, "gray")
        print("\n" + header)
        rows = {}
        for name, make in [("dpclite StereoVO", lambda: StereoVO(cam, VOParams())),
                           ("OpenCV GFTT+KLT+PnP", lambda: OpenCVBaseline(cam))]:
            all_ms, first = [], None
            for _ in range(args.repeats):
                res, ms = run_pipeline(make, images, (a, bb), "gray")
                all_ms += ms
                first = first or res
            ev = evaluate_vo(first, seq)
            rows[name] = ev | dict(ms=statistics.median(all_ms))
            n_flag = first.n_flagged if name.startswith("dpclite") else "-"
            print(f"{sid:>3} {name:<22} {ev['trans_pct']:8.3f} {ev['rot_deg']:8.4f} {ev['drift_pct']:8.3f} "
                  f"{rows[name]['ms']:9.1f} {n_flag!s:>8}")
        if sid == "06" and (a, bb) == (0, 51):
            for name, ref in [("libviso2 (reference)", LIBVISO2), ("OpenCV plain (ref.)", OPENCV_REFERENCE)]:
                print(f"{sid:>3} {name:<22} {ref['trans_pct']:8.3f} {ref['rot_deg']:8.4f} {ref['drift_pct']:8.3f} "
                      f"{ref['ms']:9.1f} {'-':>8}")
            ours = rows["dpclite StereoVO"]
            ok = all(ours[k] <= LIBVISO2[k] for k in ("trans_pct", "rot_deg", "drift_pct"))
            print(f"    accuracy target (<= libviso2 on all three): {'met' if ok else 'NOT met'}; "
                  f"speed target (<= 40 ms): {'met' if ours['ms'] <= 40 else 'NOT met'}, "
                  f"stretch (<= 21 ms): {'met' if ours['ms'] <= 21 else 'not met'}; "
                  f"speed ratio OpenCV/dpclite {rows['OpenCV GFTT+KLT+PnP']['ms'] / ours['ms']:.2f}x")
        print(f"    distance travelled {rows['dpclite StereoVO']['distance_m']:.1f} m")


if __name__ == "__main__":
    main()
