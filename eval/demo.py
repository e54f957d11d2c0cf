"""A tracker demonstration on a simulated camera path through the danger cylinder.

The camera flies the paper's control points (section 5.3) on a path that crosses the danger
cylinder radially inwards, outwards again, and then grazes it, looking at the tags; bearings are
exact or perturbed by Gaussian noise. Several tracker configurations follow the same bearings,
and a table says how each did, overall and near the cylinder.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from track import DangerCylinder, RieckTracker, TrackerConfig
from track.testing import bearings, look_at, points_on_circle

METHODS = {
    "rieck": TrackerConfig(),
    "rieck-paper": TrackerConfig.as_printed(),
    "rieck-basic": TrackerConfig(lock=False),
}


def demo_path(cylinder: DangerCylinder, frames: int = 300, height_R: float = 2.0):
    """Camera centres (frames, 3): in from 1.4 R to 0.6 R, back out to 1.4 R, then a graze.

    Each leg is straight at constant speed and starts where the last ended; the graze runs from
    there along a line tangent to the cylinder, touching it halfway. Returns (C_world, R_world_cam).
    """
    n1 = frames // 3
    n2 = frames // 3
    n3 = frames - n1 - n2
    phi = 0.4
    radial = np.array([np.cos(phi), np.sin(phi), 0.0])
    up = np.array([0.0, 0.0, height_R])
    leg_in = np.linspace(1.4, 0.6, n1)[:, None] * radial + up
    leg_out = np.linspace(0.6, 1.4, n2)[:, None] * radial + up
    # Tangent from A = 1.4 r(phi): touches the unit circle at phi + arccos(1 / 1.4).
    A = 1.4 * radial
    touch = phi + np.arccos(1 / 1.4)
    T = np.array([np.cos(touch), np.sin(touch), 0.0])
    graze = A + np.linspace(0.0, 2.0, n3 + 1)[1:, None] * (T - A) + up
    C = cylinder.to_world(np.concatenate([leg_in, leg_out, graze]))
    return C, look_at(C, cylinder.center_world, cylinder.axis_world)


@dataclass
class MethodResult:
    name: str
    errors_R: np.ndarray      # per frame, position error in units of R
    locked: np.ndarray        # per frame
    exits: int


def run_demo(frames: int = 300, noise_rad: float = 0.0, seed: int = 0, radius_m: float = 0.5):
    """Run every configuration on one simulated path; returns (distances_R, [MethodResult])."""
    points = points_on_circle(radius=radius_m)
    cyl = DangerCylinder(points)
    C, R = demo_path(cyl, frames)
    B = bearings(points, C, R)
    if noise_rad > 0:
        rng = np.random.default_rng(seed)
        B = B + rng.normal(scale=noise_rad, size=B.shape)
        B /= np.linalg.norm(B, axis=-1, keepdims=True)
    results = []
    for name, cfg in METHODS.items():
        trk = RieckTracker(points, cfg)
        trk.reset(C[0])
        err, locked, exits = [0.0], [False], 0
        for i in range(1, frames):
            e = trk.step(B[i])
            err.append(np.linalg.norm(e.C_world - C[i]) / cyl.radius)
            locked.append(e.state == "locked")
            exits += e.event == "exit"
        results.append(MethodResult(name, np.array(err), np.array(locked), exits))
    return cyl.signed_distance(C) / cyl.radius, results


def format_table(distances_R, results, close=0.03) -> str:
    near = np.abs(distances_R) <= 2 * close
    lines = [f"{'method':<13} {'median err':>11} {'max err':>9} {'near-cyl median':>16} "
             f"{'frames > 0.1 R':>15} {'locked':>7} {'exits':>6}",
             "-" * 82]
    for r in results:
        lines.append(f"{r.name:<13} {np.median(r.errors_R):11.2e} {r.errors_R.max():9.2e} "
                     f"{np.median(r.errors_R[near]):16.2e} {int((r.errors_R > 0.1).sum()):15d} "
                     f"{int(r.locked.sum()):7d} {r.exits:6d}")
    lines.append("errors in units of the danger-cylinder radius R; near-cyl: |rho - R| <= 0.06 R")
    return "\n".join(lines)
