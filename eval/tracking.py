"""``p3p track DIR``: run tracking methods side by side on a sequence's detections.

Reads ``detections.jsonl`` (bearings of P1, P2, P3 per frame), ``tags.json`` and, for
``--init gt``, ``frames.jsonl``; writes per method ``estimates/<method>.txt`` (TUM, camera to
world, readable by evo) and ``estimates/<method>.jsonl`` (one line per frame: the pose, state,
event, exit candidates and flags, and, for trackers that give them, ``covariance``, the (3, 3)
world-frame covariance of ``C_world`` as nested lists, and ``hypotheses``, the competing
positions as ``[{"C_world": [x, y, z], "weight": w}, ...]``; both null otherwise; files written
before these keys existed read as null).

Initialisation, at the first frame and after every frame that could not be used (a tag missing,
or a method that failed on a frame):

- ``gt``: the ground-truth optical centre (for studies).
- ``tag``: the pose of one control tag from its four corners (OpenCV's IPPE solver for planar
  squares), used only to choose, among the algebraic solutions of the frame's bearings, the one
  nearest it. One tag alone is too small for a precise pose, but it tells the solutions apart.
  When no solution lies within 0.25 R of it (on the danger cylinder noise can make the true
  solution complex), the tag's pose itself.

Smoothing (``smooth=True``, ``p3p track --smooth``): for a method whose tracker has ``smooth()``
(a fixed-interval smoother returning one :class:`track.Estimate` per ``step`` since the last
``reset``), ``smooth()`` is called before every re-initialisation and at the end, and its
estimates, placed at the frames of their segment, are written as method ``<method>+smooth``;
frames the method lost stay lost there.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from render.groundtruth import tum_line

from .errors import EvalError
from .methods import check_methods, make_tracker, uses_truth
from .sequence import read_control_tags, read_groundtruth

INITS = ("tag", "gt")
ESTIMATES = "estimates"


@dataclass
class FrameInput:
    index: int
    usable: bool
    bearings: np.ndarray | None          # (3, 3)
    detections: object | None            # detect.FrameDetections
    reason: str | None = None            # why the frame is not usable


def load_inputs(dataset_dir):
    """(frames, camera) from detections.jsonl and camera.json."""
    from detect import Camera, DetectError, read_detections

    root = Path(dataset_dir)
    try:
        camera = Camera.from_json(root / "camera.json")
        dets = read_detections(root)
    except DetectError as exc:
        raise EvalError(str(exc)) from None
    frames = []
    for d in dets:
        # one frame's bad record (a non-finite centre, say) loses that frame, not the sequence
        try:
            b = d.bearings_cam(camera)
        except DetectError as exc:
            frames.append(FrameInput(d.index, False, None, d, f"bad detection record: {exc}"))
            continue
        frames.append(FrameInput(d.index, b is not None, b, d,
                                 None if b is not None else (d.reason or "detections unusable")))
    return frames, camera


def tag_pose(frame: FrameInput, camera, tags) -> np.ndarray | None:
    """Optical centre (3,) from the largest detected control tag's corners (IPPE), or None."""
    import cv2

    from detect import normalized_from_pixels

    best, area = None, 0.0
    for j, tid in enumerate(tags.ids):
        det = frame.detections.tags.get(tid) if frame.detections is not None else None
        if det is None:
            continue
        c = np.asarray(det.corners_px, float)
        d1, d2 = c[2] - c[0], c[3] - c[1]
        a = 0.5 * abs(d1[0] * d2[1] - d1[1] * d2[0])  # area of the quad from its diagonals
        if a > area:
            best, area = (j, c), a
    if best is None:
        return None
    j, corners_px = best
    xy = normalized_from_pixels(corners_px, camera)
    ok, rvec, tvec = cv2.solvePnP(tags.corners_world[j], xy.astype(np.float64), np.eye(3), None,
                                  flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return None
    R_cw, _ = cv2.Rodrigues(rvec)
    return (-R_cw.T @ tvec).ravel()


def initial_centre(frame: FrameInput, k: int, init: str, camera, tags, gt) -> np.ndarray | None:
    if init == "gt":
        return gt.C_world[k]
    guess = tag_pose(frame, camera, tags)
    if guess is None:
        return None
    try:
        from track.solvers import solve_p3p
    except ImportError:  # without the algebraic solvers, the tag pose itself
        return guess
    sol = solve_p3p(frame.bearings[None], tags.points_world[None], method="gao-chen")
    C = sol.C_world[0][sol.valid[0]]
    if C.size == 0:
        return guess
    best = C[np.argmin(np.linalg.norm(C - guess, axis=1))]
    # On the danger cylinder noise can make the true (double) solution complex: the nearest
    # one left is then another branch, far from the tag's pose, which is the better start.
    from track.cylinder import circumcircle
    from track.baselines import MAX_JUMP

    if np.linalg.norm(best - guess) > MAX_JUMP * circumcircle(tags.points_world)[1]:
        return guess
    return best


def covariance_record(covariance) -> list | None:
    """A (3, 3) world-frame covariance as a nested list; None when absent or not finite."""
    if covariance is None:
        return None
    cov_world = np.asarray(covariance, float)
    if cov_world.shape != (3, 3) or not np.all(np.isfinite(cov_world)):
        return None
    return cov_world.tolist()


def hypotheses_record(hypotheses) -> list[dict] | None:
    """[{"C_world": (3,), "weight": w}, ...] of a :class:`track.estimate.Hypotheses`, rows that
    are not finite left out; None when the tracker keeps a single answer."""
    if hypotheses is None:
        return None
    return [{"C_world": np.asarray(C_world, float).tolist(), "weight": float(weight)}
            for C_world, weight in hypotheses
            if np.all(np.isfinite(C_world)) and np.isfinite(weight)]


def _estimate_record(index, timestamp, est=None, error=None, lost_reason=None) -> dict:
    """One line of ``estimates/<method>.jsonl``: the estimate of frame ``index``, or a lost
    frame (``est`` None) with its reason and, when the method raised, its error."""
    if est is None:
        return {"index": int(index), "timestamp": float(timestamp), "state": "lost",
                "C_world": None, "R_world_cam": None, "event": None, "candidates": None,
                "flags": [], "covariance": None, "hypotheses": None, "reason": lost_reason,
                **({"error": error} if error else {})}
    from track.estimate import BAD_BEARINGS, describe_flags

    if isinstance(est.flags, (int, np.integer)) and est.flags & BAD_BEARINGS:
        return _estimate_record(index, timestamp, lost_reason="bearings not finite or not "
                                "unit length; the tracker did not use the frame")
    cand = est.candidates
    return {
        "index": int(index), "timestamp": float(timestamp), "state": str(est.state),
        "C_world": np.asarray(est.C_world, float).tolist(),
        "R_world_cam": np.asarray(est.R_world_cam, float).tolist(),
        "event": str(est.event),
        "candidates": None if cand is None else np.asarray(cand, float).tolist(),
        "flags": list(describe_flags(est.flags)) if isinstance(est.flags, (int, np.integer))
        else list(est.flags or ()),
        "covariance": covariance_record(getattr(est, "covariance", None)),
        "hypotheses": hypotheses_record(getattr(est, "hypotheses", None)),
    }


def run_method(name, frames, timestamps, camera, tags, gt, init="tag") -> list[dict]:
    """One method over every frame; a frame it cannot use, or fails on, is recorded as lost."""
    return track_method(name, frames, timestamps, camera, tags, gt, init)[0]


def can_smooth(tracker) -> bool:
    """Whether a tracker has ``smooth()``: a fixed-interval smoother over its recorded frames."""
    return callable(getattr(tracker, "smooth", None))


def track_method(name, frames, timestamps, camera, tags, gt, init="tag", smooth=False):
    """One method over every frame, and its smoothed estimates.

    Returns (records, smoothed): one record per frame (see :func:`_estimate_record`), and, when
    ``smooth`` is set and the tracker has ``smooth()``, the records of ``<name>+smooth`` (else
    None): each segment of frames between re-initialisations smoothed as a whole
    (:func:`smooth_segment`), the frames the method lost kept lost.
    """
    tracker = make_tracker(name, tags.points_world, camera)
    truth = uses_truth(tracker)
    smooth = smooth and can_smooth(tracker)
    records, smoothed, segment = [], [], []   # segment: record positions stepped since reset
    need_init = True
    for k, f in enumerate(frames):
        ts = timestamps[k]
        if not f.usable:
            records.append(_estimate_record(f.index, ts,
                                            lost_reason=f.reason or "detections unusable"))
            need_init = True
            continue
        try:
            if need_init:
                C0 = initial_centre(f, k, init, camera, tags, gt)
                if C0 is None:
                    records.append(_estimate_record(f.index, ts, lost_reason="no initial pose"))
                    continue
                if smooth and segment:
                    smoothed.extend(smooth_segment(tracker, records, segment, len(smoothed)))
                    segment = []
                tracker.reset(C0)
                need_init = False
            segment.append(len(records))
            est = tracker.step(f.bearings, C_true_world=gt.C_world[k] if truth else None)
            records.append(_estimate_record(f.index, ts, est))
        except Exception as exc:  # noqa: BLE001 - a method failing on a frame loses the frame
            records.append(_estimate_record(f.index, ts, error=f"{type(exc).__name__}: {exc}",
                                            lost_reason="method raised"))
            need_init = True
    if not smooth:
        return records, None
    if segment:
        smoothed.extend(smooth_segment(tracker, records, segment, len(smoothed)))
    return records, smoothed + records[len(smoothed):]


def smooth_segment(tracker, records, segment, start) -> list[dict]:
    """The smoothed records of ``records[start:segment[-1] + 1]``.

    ``segment`` lists the positions in ``records`` of the frames stepped since the last reset
    (the last of them may have raised). ``tracker.smooth()`` returns one estimate per step (with
    or without the one that raised); they take those frames' places, lost frames stay lost. A
    ``smooth()`` that raises, or returns another number of estimates, loses the segment's
    frames, with the error.
    """
    stepped = [j for j in segment if records[j].get("reason") != "method raised"]
    try:
        estimates = list(tracker.smooth())
        if len(estimates) == len(segment) > len(stepped):  # the raising step counted too
            estimates = estimates[:-1]
        if len(estimates) != len(stepped):
            raise ValueError(f"smooth() returned {len(estimates)} estimates for "
                             f"{len(stepped)} steps")
    except Exception as exc:  # noqa: BLE001 - a failing smoother loses its segment
        error = f"{type(exc).__name__}: {exc}"
        return [_estimate_record(r["index"], r["timestamp"], error=error,
                                 lost_reason="smooth raised") if j in segment else dict(r)
                for j, r in enumerate(records[start:segment[-1] + 1], start)]
    out = [dict(r) for r in records[start:segment[-1] + 1]]
    for j, est in zip(stepped, estimates):
        r = records[j]
        out[j - start] = _estimate_record(r["index"], r["timestamp"], est)
    return out


def write_estimates(out_dir: Path, name: str, records: list[dict]) -> None:
    from render.files import atomic_write_text

    out_dir.mkdir(parents=True, exist_ok=True)
    safe = name.replace(":", "__").replace("/", "_")
    atomic_write_text(out_dir / f"{safe}.jsonl",
                      "".join(json.dumps(r) + "\n" for r in records), fsync=False)
    atomic_write_text(out_dir / f"{safe}.txt",
                      "".join(tum_line(r["timestamp"], r["R_world_cam"], r["C_world"]) + "\n"
                              for r in records if r["C_world"] is not None), fsync=False)


def estimate_file(dataset_dir, name: str) -> Path:
    return Path(dataset_dir) / ESTIMATES / (name.replace(":", "__").replace("/", "_") + ".jsonl")


SMOOTH_SUFFIX = "+smooth"


def smoothed_name(name: str) -> str:
    """The method name of ``name``'s smoothed estimates."""
    return name + SMOOTH_SUFFIX


def run_order(names) -> list[str]:
    """``names`` in the order ``p3p run`` writes them: the default methods first, in their
    order, each ``<method>+smooth`` after its method, then the others by name."""
    from .methods import DEFAULT_METHODS

    names = set(names)
    known = [n for m in DEFAULT_METHODS for n in (m, smoothed_name(m)) if n in names]
    rest = sorted(names - set(known),
                  key=lambda n: (n.removesuffix(SMOOTH_SUFFIX), n.endswith(SMOOTH_SUFFIX)))
    return known + rest


def track_sequence(dataset_dir, methods, init: str = "tag", progress: bool = True,
                   smooth: bool = False) -> list[str]:
    """Run ``methods`` on the sequence in ``dataset_dir``; returns the methods written.

    With ``smooth``, every method whose tracker has ``smooth()`` also writes
    ``<method>+smooth`` (listed after it); without it, a ``<method>+smooth`` left from an earlier
    run of a method rerun now is removed, as it no longer belongs to its estimates.
    """
    if init not in INITS:
        raise EvalError(f"--init must be one of {INITS}, got {init!r}")
    methods = check_methods(methods)
    root = Path(dataset_dir)
    if not root.is_dir():
        raise EvalError(f"dataset folder {root} does not exist")
    frames, camera = load_inputs(root)
    tags = read_control_tags(root)
    gt = read_groundtruth(root)
    if len(gt) != len(frames) or np.any(gt.index != np.array([f.index for f in frames])):
        raise EvalError(f"{root}: detections.jsonl and frames.jsonl list different frames; "
                        "rerun p3p detect")
    from tqdm import tqdm

    from render.files import remove_stale_temporaries
    from render.lock import folder_lock

    written = []
    with folder_lock(root, "p3p track", EvalError):   # one writer per dataset folder
        remove_stale_temporaries(root / ESTIMATES)    # what a killed run was writing
        for name in tqdm(methods, desc="track", unit="method", disable=not progress):
            records, smoothed = track_method(name, frames, gt.timestamp, camera, tags, gt, init,
                                             smooth)
            write_estimates(root / ESTIMATES, name, records)
            written.append(name)
            if smoothed is None:
                remove_estimates(root, smoothed_name(name))
            else:
                write_estimates(root / ESTIMATES, smoothed_name(name), smoothed)
                written.append(smoothed_name(name))
    return written


def remove_estimates(dataset_dir, name: str) -> None:
    """Delete method ``name``'s estimate files (.jsonl and .txt), if any."""
    path = estimate_file(dataset_dir, name)
    path.unlink(missing_ok=True)
    path.with_suffix(".txt").unlink(missing_ok=True)


def read_estimates(dataset_dir, name: str) -> list[dict]:
    """The records of ``estimates/<name>.jsonl`` (see :func:`_estimate_record`), each checked
    by :func:`check_estimate_record`."""
    from .sequence import read_jsonl

    path = estimate_file(dataset_dir, name)
    if not path.is_file():
        raise EvalError(f"{path} is missing; run p3p track {dataset_dir} --methods {name}")
    return [check_estimate_record(r, path, n) for n, r in enumerate(read_jsonl(path), 1)]


def _shaped(value, shape, field):
    """``value`` as a float array of ``shape`` (numbers may be NaN: a pose the method did not
    find); ValueError naming ``field`` otherwise."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        a = None
    if a is None or a.shape != shape:
        raise ValueError(f"{field} must be {' x '.join(map(str, shape))} numbers or null, got "
                         f"{value!r:.60}")
    return a


def check_estimate_record(rec: dict, path, n: int) -> dict:
    """One line of an estimates file, checked: an integer index, a finite timestamp, a state
    string, C_world (3) and R_world_cam (3 x 3) both given or both null, event null or a
    string, flags a list, covariance null or 3 x 3, hypotheses null or a list. Returns it;
    :class:`EvalError` names the line and the field."""
    try:
        index = rec.get("index")
        if not isinstance(index, int) or isinstance(index, bool):
            raise ValueError(f"index must be an integer, got {index!r:.40}")
        ts = rec.get("timestamp")
        if isinstance(ts, bool) or not isinstance(ts, (int, float)) or not np.isfinite(ts):
            raise ValueError(f"timestamp must be a finite number, got {ts!r:.40}")
        if not isinstance(rec.get("state"), str):
            raise ValueError(f"state must be a string, got {rec.get('state')!r:.40}")
        C, R = rec.get("C_world"), rec.get("R_world_cam")
        if (C is None) != (R is None):
            raise ValueError("C_world and R_world_cam must both be given or both be null")
        if C is not None:
            _shaped(C, (3,), "C_world")
            _shaped(R, (3, 3), "R_world_cam")
        if not isinstance(rec.get("event"), (str, type(None))):
            raise ValueError(f"event must be a string or null, got {rec.get('event')!r:.40}")
        if not isinstance(rec.get("flags", []), list):
            raise ValueError(f"flags must be a list, got {rec.get('flags')!r:.40}")
        if rec.get("covariance") is not None:
            _shaped(rec["covariance"], (3, 3), "covariance")
        if not isinstance(rec.get("hypotheses"), (list, type(None))):
            raise ValueError(f"hypotheses must be a list or null, got "
                             f"{rec.get('hypotheses')!r:.40}")
    except ValueError as exc:
        raise EvalError(f"{path} line {n}: {exc}; rerun p3p track") from None
    return rec
