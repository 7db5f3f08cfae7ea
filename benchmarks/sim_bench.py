"""Benchmark of the synthetic-world renderer (chapter 4): stereo frames per second.

Renders the frames of one default drive and reports the median time per stereo frame for
the grayscale pair (cameras 0/1), the colour pair (2/3), and a complete dataset frame
(all four cameras plus PNG encoding, as ``synthetic_dataset`` writes it), and the grayscale
pair with every effect of the ``kitti`` preset on (traffic, motion blur, sensor, auto-exposure,
rig, bumps, hard facades, the sun; ``dpclite.sim_effects``), then with the scene's shadows added
(``--scene-shadow``, in no preset), side by side with the clean pair, and the PNG
encoding the datasets use against OpenCV's default. Prints
the machine and its load average: on a shared machine other jobs slow every number down.

    python benchmarks/sim_bench.py [--frames 100] [--resolution half|full]
"""

from __future__ import annotations

import argparse
import statistics
import time

import cv2
import numpy as np

from machine_info import machine_description

from dpclite.sim import SimParams, Sensor, T_cam_cam0, build_world, render_frame, render_setup, scale_params, true_projections
from dpclite.kitti import png_flags
from dpclite.sim_render import Camera, make_textures, render


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--resolution", choices=("half", "full"), default="half")
    parser.add_argument("--seed", type=int, default=2018)
    args = parser.parse_args()

    print(machine_description(), f"| OpenCV {cv2.__version__}, numpy {np.__version__}")
    t0 = time.perf_counter()
    textures = make_textures(args.seed)
    t_tex = time.perf_counter() - t0
    params = SimParams(seed=args.seed, n_frames=args.frames, resolution=args.resolution)
    t0 = time.perf_counter()
    world = build_world(params, 0)
    t_world = time.perf_counter() - t0
    P, (W, H) = true_projections(args.resolution)
    cams = {k: Camera(P[k][:, :3], W, H) for k in range(4)}
    T_cc0 = {k: T_cam_cam0(P[k]) for k in range(4)}
    print(f"textures {t_tex:.2f} s, world ({len(world.scene)} quads) and drive {t_world:.2f} s; "
          f"{args.frames} frames at {W}x{H}")

    def time_pair(pair, encode=False):
        times = []
        for i in range(args.frames):
            T_c0_G = np.linalg.inv(world.drive.poses[i])
            t = time.perf_counter()
            for k in pair:
                img = render(world.scene, textures, cams[k], T_cc0[k] @ T_c0_G, colour=k >= 2)
                if encode:
                    cv2.imencode(".png", img if k < 2 else cv2.cvtColor(img, cv2.COLOR_RGB2BGR), png_flags())
            times.append(time.perf_counter() - t)
        return statistics.median(times)

    gray = time_pair((0, 1))
    colour = time_pair((2, 3))
    full = time_pair((0, 1, 2, 3), encode=True)
    print(f"grayscale stereo pair (cams 0/1): median {gray * 1e3:6.1f} ms  -> {1 / gray:5.1f} stereo frames/s")
    print(f"colour stereo pair    (cams 2/3): median {colour * 1e3:6.1f} ms  -> {1 / colour:5.1f} stereo frames/s")
    print(f"dataset frame (4 cams + PNG)    : median {full * 1e3:6.1f} ms  -> {1 / full:5.1f} frames/s")

    # PNG: the course's flags (kitti.png_flags: stored at its default level 0; Huffman only after the sub
    # filter at level 1) against OpenCV's default
    frames = [render(world.scene, textures, cams[0], T_cc0[0] @ np.linalg.inv(world.drive.poses[i]))
              for i in range(0, args.frames, max(args.frames // 20, 1))]
    for name, flags in (("course, stored (png_flags())", png_flags()), ("course, level 1 (png_flags(1))", png_flags(1)),
                        ("OpenCV default, level 1", [cv2.IMWRITE_PNG_COMPRESSION, 1])):
        t = time.perf_counter()
        bufs = [cv2.imencode(".png", f, flags)[1] for f in frames]
        t_enc = (time.perf_counter() - t) / len(frames)
        t = time.perf_counter()
        for b in bufs:
            cv2.imdecode(b, cv2.IMREAD_UNCHANGED)
        t_dec = (time.perf_counter() - t) / len(frames)
        print(f"PNG {name:30s}: encode {t_enc * 1e3:5.2f} ms, decode {t_dec * 1e3:5.2f} ms, "
              f"{np.mean([len(b) for b in bufs]) / 1024:5.0f} KiB per gray image")

    # every effect of the kitti preset, grayscale pair (what the kitti preset writes), beside the clean pair
    # and with the scene's shadows added too (--scene-shadow, in no preset): every effect the world has
    for label, extra in (("all kitti effects", {}), ("kitti + scene shadows", {"scene_shadow": 0.5})):
        fx_params = SimParams(**{**scale_params("small", "kitti").__dict__, "n_frames": args.frames,
                                 "n_sequences": 1, "resolution": args.resolution, "seed": args.seed, **extra})
        fx_world = build_world(fx_params, 0)
        fx_textures = make_textures(args.seed, extra=True)
        fx_cams, fx_T, _, P_nom, _ = render_setup(fx_params)
        sensor = Sensor(fx_params, 0, args.frames, (H, W), P_nom[0])
        rng = np.random.default_rng(0)
        fx_times = []
        for i in range(args.frames):
            t = time.perf_counter()
            imgs = render_frame(fx_world, fx_textures, fx_cams, fx_T, i, fx_params.exposure_ms / 1000.0)
            sensor.expose(imgs, i, 1.0, rng)
            fx_times.append(time.perf_counter() - t)
        all_fx = statistics.median(fx_times)
        print(f"grayscale pair, {label:21s}: median {all_fx * 1e3:6.1f} ms  -> {1 / all_fx:5.1f} stereo frames/s "
              f"({all_fx / gray:.2f}x the clean pair's time)")
    print(machine_description(), f"| OpenCV {cv2.__version__}, numpy {np.__version__}")


if __name__ == "__main__":
    main()
