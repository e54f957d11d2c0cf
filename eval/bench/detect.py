"""Detection benchmark: time per frame on one core and centre error, every backend on the same frames.

    python -m eval.bench.detect                       # synthetic exact frames (no renderer needed)
    python -m eval.bench.detect --dataset DIR [DIR ...]  # datasets from p3p render (ground
                                                      # truth from DIR/frames.jsonl), pooled
    python -m eval.bench.detect --render paper-crossing --quality shaded --spp 16 --frames 20

Rows: the upstream library with its default options and tuned ones (quad_decimate,
refine_edges, the edge refit of :mod:`detect.refine`), and OpenCV's aruco backend with its own
corner refinements and with the edge refit. Time is CPU time of the calling thread (one core:
libapriltag with one thread, OpenCV with ``setNumThreads(1)``), the median over repeats of each
frame, averaged over frames; wall time beside it. Errors are against the exact projections of
the tag centres and corners in ``frames.jsonl``, over the tags marked visible there.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from detect import make_detector, read_dataset, read_gray_image
from detect.roi import RoiDetector

#: (label, backend, options); "regions": search around the previous frame's tags.
CONFIGS = [
    ("apriltag default (decimate 2, refine_edges)", "apriltag", {}),
    ("apriltag decimate 1", "apriltag", {"decimate": 1.0}),
    ("apriltag decimate 2, no refine_edges", "apriltag", {"refine_edges": False}),
    ("apriltag decimate 3", "apriltag", {"decimate": 3.0}),
    ("apriltag decimate 2, blur 0.8", "apriltag", {"blur": 0.8}),
    ("apriltag decimate 1.5, blur 0.6", "apriltag", {"decimate": 1.5, "blur": 0.6}),
    ("apriltag decimate 2 + edge refit", "apriltag", {"subpixel": "edges"}),
    ("apriltag decimate 2 + template", "apriltag", {"subpixel": "template"}),
    ("apriltag decimate 1.5, blur 0.6 + edge refit", "apriltag",
     {"decimate": 1.5, "blur": 0.6, "subpixel": "edges"}),
    ("apriltag tuned: decimate 1.5, blur 0.6 + template", "apriltag",
     {"decimate": 1.5, "blur": 0.6, "subpixel": "template"}),
    ("aruco cornerSubPix", "aruco", {"refinement": "subpix"}),
    ("aruco contour", "aruco", {"refinement": "contour"}),
    ("aruco apriltag refinement", "aruco", {"refinement": "apriltag"}),
    ("aruco + edge refit", "aruco", {"refinement": "edges"}),
    ("aruco + template (tuned)", "aruco", {"refinement": "template"}),
    ("apriltag tuned, regions of interest", "apriltag",
     {"decimate": 1.5, "blur": 0.6, "subpixel": "template", "regions": True}),
]


def load_frames(dataset_dir: Path, limit: int | None):
    dataset = read_dataset(dataset_dir)
    truth = [json.loads(s) for s in (dataset_dir / "frames.jsonl").read_text().splitlines()
             if s.strip()]
    by_index = {t["index"]: t for t in truth}
    frames = []
    for index, rel in dataset.frames[:limit]:
        gt = {int(k): v for k, v in by_index[index]["tags"].items() if v.get("visible", True)}
        frames.append((read_gray_image(dataset_dir / rel), gt))
    return dataset, frames


def run_config(backend, options, family, frames, repeats, control_ids):
    options = dict(options)
    regions = options.pop("regions", False)
    det = make_detector(backend, family, **options)
    if regions:
        det = RoiDetector([det], control_ids)
    cpu, wall, centre_err, corner_err = [], [], [], []
    found = visible = false = 0
    for image, gt in frames:
        c_times, w_times = [], []
        for _ in range(repeats):
            c0, w0 = time.thread_time(), time.perf_counter()
            result = det.detect(image)
            c_times.append(time.thread_time() - c0)
            w_times.append(time.perf_counter() - w0)
        cpu.append(np.median(c_times))
        wall.append(np.median(w_times))
        visible += len(gt)
        for d in result:
            if d.tag_id in gt:
                found += 1
                centre_err.append(d.center_px - gt[d.tag_id]["center_px"])
                corner_err.append(d.corners_px - np.asarray(gt[d.tag_id]["corners_px"]))
            else:
                false += 1
    ce = np.array(centre_err).reshape(-1, 2)
    ke = np.array(corner_err).reshape(-1, 2)
    rms = lambda e: float(np.sqrt((e ** 2).sum(axis=1).mean())) if len(e) else float("nan")
    scans = f" ({det.full_scans} whole-frame scans)" if regions else ""
    return {"found": found, "visible": visible, "other": false, "note": scans,
            "centre_rms": rms(ce), "centre_max": float(np.linalg.norm(ce, axis=1).max())
            if len(ce) else float("nan"), "corner_rms": rms(ke),
            "cpu_ms": 1e3 * float(np.mean(cpu)), "wall_ms": 1e3 * float(np.mean(wall))}


def _pool(parts, n_frames):
    """Results of several datasets as one: counts added, RMS and means weighted."""
    tags = np.array([p["found"] for p in parts], float)
    frames = np.array(n_frames, float)
    out = {k: sum(p[k] for p in parts) for k in ("found", "visible", "other")}
    for k in ("centre_rms", "corner_rms"):
        out[k] = float(np.sqrt(np.nansum(tags * np.array([p[k] for p in parts]) ** 2)
                               / max(tags.sum(), 1)))
    out["centre_max"] = float(np.nanmax([p["centre_max"] for p in parts]))
    for k in ("cpu_ms", "wall_ms"):
        out[k] = float((frames * np.array([p[k] for p in parts])).sum() / frames.sum())
    out["note"] = "".join(p["note"] for p in parts[:1]) if len(parts) == 1 else (
        f" ({sum(int(p['note'].split('(')[1].split()[0]) for p in parts)} whole-frame scans)"
        if parts[0]["note"] else "")
    return out


def print_table(rows, title):
    head = ("configuration", "tags found", "centre RMS px", "centre max px", "corner RMS px",
            "CPU ms/frame", "wall ms/frame")
    lines = [head] + [(label + r["note"], f"{r['found']}/{r['visible']}" + (f" +{r['other']}" if r["other"]
                                                                 else ""),
                       f"{r['centre_rms']:.4f}", f"{r['centre_max']:.3f}",
                       f"{r['corner_rms']:.4f}", f"{r['cpu_ms']:.2f}", f"{r['wall_ms']:.2f}")
                      for label, r in rows]
    widths = [max(len(str(x[i])) for x in lines) for i in range(len(head))]
    print(title)
    for k, line in enumerate(lines):
        print("| " + " | ".join(str(x).ljust(w) if i == 0 else str(x).rjust(w)
                                for i, (x, w) in enumerate(zip(line, widths))) + " |")
        if k == 0:
            print("|" + "|".join("-" * (w + 2) for w in widths) + "|")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m eval.bench.detect", description=__doc__.split("\n")[0])
    p.add_argument("--dataset", type=Path, nargs="+",
                   help="dataset folders with frames.jsonl ground truth (frames pooled; "
                        "one tag family and camera size)")
    p.add_argument("--render", metavar="SCENE", help="render SCENE first (needs render/ and Mitsuba)")
    p.add_argument("--quality", default="shaded", help="render quality (default shaded)")
    p.add_argument("--spp", type=int, default=16, help="render samples per pixel (default 16)")
    p.add_argument("--frames", type=int, default=20, help="frames to use (default 20)")
    p.add_argument("--repeats", type=int, default=5, help="timed detections per frame (median)")
    p.add_argument("--noise", type=float, default=1.0,
                   help="synthetic frames: Gaussian noise sigma in 8-bit levels (default 1)")
    args = p.parse_args(argv)
    cv2.setNumThreads(1)
    tmp = None
    if args.render:
        from render import render_sequence  # eval/ may use render/; detect/ never does

        tmp = tempfile.TemporaryDirectory(prefix="bench-detect-")
        roots = [Path(tmp.name) / args.render]
        render_sequence(args.render, roots[0], frames=args.frames, quality=args.quality,
                        spp=args.spp, progress=True)
        source = f"{args.render} rendered by Mitsuba, {args.quality}, {args.spp} spp"
    elif args.dataset:
        roots = args.dataset
        source = "datasets " + ", ".join(str(r) for r in roots)
    else:
        from detect.synthetic import write_synthetic_dataset

        tmp = tempfile.TemporaryDirectory(prefix="bench-detect-")
        roots = [write_synthetic_dataset(Path(tmp.name) / "synthetic", n_frames=args.frames,
                                         noise_sigma=args.noise)]
        source = (f"synthetic exact frames (box-filtered, 8x8 jittered samples per pixel, "
                  f"noise sigma {args.noise})")
    pooled = [load_frames(root, args.frames) for root in roots]
    family = pooled[0][0].families[0]
    h, w = pooled[0][1][0][0].shape
    n_frames = sum(len(frames) for _, frames in pooled)
    rows = []
    for label, backend, options in CONFIGS:
        parts = [run_config(backend, options, family, frames, args.repeats, dataset.control_ids)
                 for dataset, frames in pooled]
        rows.append((label, _pool(parts, [len(f) for _, f in pooled])))
    print_table(rows, f"Detection on {n_frames} frames {w}x{h} of {source}; {family}; "
                      f"one core, median of {args.repeats} runs per frame")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
