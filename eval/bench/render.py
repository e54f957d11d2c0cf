"""Render throughput at the scene's resolution: ms/frame and frames/s per variant and quality.

    python -m eval.bench.render [--scene default] [--frames 30] [--scalar-frames 2]

For each variant (cuda_ad_rgb when a GPU is there, llvm_ad_rgb, scalar_rgb) and each quality
(``clean``: albedo, 4 samples on a fixed grid; ``shaded``: direct light with shadows, 16 spp) the
scene is loaded once and the camera moved per frame, as ``render_sequence`` does. The first
frame (kernel compilation) is timed separately. "render" is Mitsuba alone, "frame" adds what a
dataset frame costs besides (grey conversion, sensor effects, PNG encoding; no disk). The naive
way beside it reloads the scene for every frame and renders with the ``path`` integrator at 64
spp. Side by side in one run, on whatever else the machine is doing: compare rows, not runs.
JIT variants replay the first frame's kernels (``drjit.freeze``); the "not frozen" row re-traces
every frame. Dr.Jit caches compiled kernels in ~/.drjit: for a cold first frame run with a fresh
HOME, e.g. ``HOME=$(mktemp -d) python -m eval.bench.render``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def _time_quality(scene, quality, frames, spp=None, freeze=True):
    from render.mitsuba_scene import MitsubaRenderer
    from render.sensor import distortion_maps
    from render.sequence import _encode_png, frame_seed, render_frame

    t0 = time.perf_counter()
    r = MitsubaRenderer(scene, quality, spp=spp, freeze=freeze)
    load_s = time.perf_counter() - t0
    idx = scene.frame_indices(frames + 1)
    tr = scene.trajectory
    t0 = time.perf_counter()
    r.render(tr.R_world_cam[idx[0]], tr.C_world[idx[0]], seed=1)
    first_s = time.perf_counter() - t0
    render_s, frame_s = [], []
    maps = distortion_maps(scene.camera)
    for f in idx[1:]:
        t0 = time.perf_counter()
        r.render(tr.R_world_cam[f], tr.C_world[f], seed=frame_seed(scene.seed, int(f)))
        render_s.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        _encode_png(render_frame(scene, r, int(f), spp=r.spp, maps=maps))
        frame_s.append(time.perf_counter() - t0)
    return {"load_s": load_s, "first_s": first_s, "render_ms": 1e3 * float(np.median(render_s)),
            "frame_ms": 1e3 * float(np.median(frame_s)), "n": len(render_s), "spp": r.spp}


def _time_naive(scene, frames, spp=64):
    """Reload the scene for every frame, ``path`` integrator at ``spp``."""
    import mitsuba as mi

    from render.mitsuba_scene import scene_dict

    idx = scene.frame_indices(frames + 1)
    times = []
    for k, f in enumerate(idx):
        t0 = time.perf_counter()
        d = scene_dict(scene, "shaded", spp=spp)
        d["integrator"] = {"type": "path"}
        d["camera"]["to_world"] = mi.ScalarTransform4f(
            __import__("render.mitsuba_scene", fromlist=["x"]).mitsuba_to_world(
                scene.trajectory.R_world_cam[f], scene.trajectory.C_world[f]))
        s = mi.load_dict(d)
        np.array(mi.render(s, spp=spp, seed=int(f)))
        times.append(time.perf_counter() - t0)
    return {"first_s": times[0], "frame_ms": 1e3 * float(np.median(times[1:])), "n": len(times) - 1}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eval.bench.render", description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="default")
    ap.add_argument("--frames", type=int, default=30, help="timed frames per row (GPU/LLVM)")
    ap.add_argument("--scalar-frames", type=int, default=2, help="timed frames per scalar_rgb row")
    ap.add_argument("--naive-frames", type=int, default=3)
    ap.add_argument("--naive-scalar", action="store_true",
                    help="also time the naive way with scalar_rgb (minutes per frame)")
    ap.add_argument("--variants", nargs="*", default=None,
                    help="default: cuda_ad_rgb (if a GPU is there), llvm_ad_rgb, scalar_rgb")
    args = ap.parse_args(argv)

    import drjit as dr
    import mitsuba as mi

    import scenes
    from render import variant as V

    scene = scenes.load(args.scene)
    variants = args.variants
    if variants is None:
        variants = [v for v, ok in (("cuda_ad_rgb", V._cuda_available()),
                                    ("llvm_ad_rgb", (V._llvm_version() or (0,)) >= V.MIN_LLVM),
                                    ("scalar_rgb", True)) if ok]
    cam = scene.camera
    print(f"load average {os.getloadavg()[0]:.2f} at start; "
          f"scene {scene.name}: {cam.width} x {cam.height}, {os.cpu_count()} CPU cores, "
          f"mitsuba {mi.__version__}, drjit {dr.__version__}"
          + (f", LLVM {'.'.join(map(str, V._llvm_version()))}" if V._llvm_version() else ""))
    header = (f"{'variant':12s} {'way':28s} {'spp':>4s} {'frames':>6s} {'load s':>7s} "
              f"{'1st frame s':>11s} {'render ms':>10s} {'frame ms':>9s} {'frames/s':>9s}")
    print(header)
    print("-" * len(header))
    for v in variants:
        mi.set_variant(v)
        n = args.scalar_frames if v.startswith("scalar") else args.frames
        rows = [("clean", True, "clean (loaded once)"), ("shaded", True, "shaded (loaded once)")]
        if not v.startswith("scalar"):
            rows.insert(1, ("clean", False, "clean (once, not frozen)"))
        for quality, freeze, label in rows:
            r = _time_quality(scene, quality, n, freeze=freeze)
            print(f"{v:12s} {label:28s} {r['spp']:4d} {r['n']:6d} "
                  f"{r['load_s']:7.2f} {r['first_s']:11.2f} {r['render_ms']:10.1f} "
                  f"{r['frame_ms']:9.1f} {1e3 / r['frame_ms']:9.2f}", flush=True)
        if v.startswith("scalar") and not args.naive_scalar:
            continue
        nn = max(1, min(args.naive_frames, n))
        r = _time_naive(scene, nn)
        print(f"{v:12s} {'naive: reload, path 64 spp':28s} {64:4d} {r['n']:6d} {'':>7s} "
              f"{r['first_s']:11.2f} {'':>10s} {r['frame_ms']:9.1f} {1e3 / r['frame_ms']:9.2f}",
              flush=True)
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
