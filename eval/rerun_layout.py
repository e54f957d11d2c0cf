"""The recording's layout: the blueprint of its views, the 3D view's eye, the cylinder's wireframe.

The views are the scene in 3D (framed on the tags and the camera path), the image with its
overlays, the errors on a log scale, the distance to the cylinder, the lock state and the
trackers' events; :mod:`eval.rerun_log` fills them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

#: The error plots draw log10 of the error, floored here (in R, and in degrees).
ERROR_FLOOR_R = 1e-5
ROTATION_FLOOR_DEG = 1e-4
#: The distance plot's band and the frames the weak direction is drawn on, in R.
NEAR_R = 0.05

CYLINDER_CIRCLES = 5
CYLINDER_LINES = 12
CIRCLE_SEGMENTS = 96


def method_path(method: str, *rest: str) -> str:
    """``/world/methods/<method>/...`` with the method's name escaped as one path part."""
    return "/".join(["/world/methods", rr.escape_entity_path_part(method), *rest])


def cylinder_wireframe(center_world, axis_world, radius: float, s_from: float, s_to: float,
                       circles: int = CYLINDER_CIRCLES, lines: int = CYLINDER_LINES) -> list:
    """Line strips of the cylinder between heights ``s_from`` and ``s_to`` along its axis:
    ``circles`` circles and ``lines`` vertical lines, each an (N, 3) array in world units."""
    a = np.asarray(axis_world, float)
    a = a / np.linalg.norm(a)
    c = np.asarray(center_world, float)
    u = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    phi = np.linspace(0.0, 2.0 * np.pi, CIRCLE_SEGMENTS + 1)
    ring = radius * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)
    strips = [c + s * a + ring for s in np.linspace(s_from, s_to, circles)]
    for p in np.linspace(0.0, 2.0 * np.pi, lines, endpoint=False):
        foot = c + radius * (np.cos(p) * u + np.sin(p) * v)
        strips.append(np.stack([foot + s_from * a, foot + s_to * a]))
    return strips



# -- where the 3D view's eye goes --------------------------------------------------------------
@dataclass(frozen=True)
class Eye:
    """The 3D view's initial eye: ``position`` looking at ``look_target``, ``up`` up (world)."""

    position: tuple[float, float, float]
    look_target: tuple[float, float, float]
    up: tuple[float, float, float]


def scene_eye(points_world, up_world, elevation_deg: float = 30.0,
              fov_y_deg: float = 55.0) -> Eye:
    """An eye that frames ``points_world`` (N, 3; the tags and the camera path).

    It looks at the centre of their bounding box, from the side across the points' longest
    horizontal extent (so the path runs across the picture), ``elevation_deg`` above the plane
    normal to ``up_world``, from as far as a view of ``fov_y_deg`` needs to hold the points,
    with a margin.
    """
    P = np.asarray(points_world, float)
    up = np.asarray(up_world, float)
    up = up / np.linalg.norm(up)
    lo, hi = P.min(axis=0), P.max(axis=0)
    centre = 0.5 * (lo + hi)
    flat = (P - centre) - np.outer((P - centre) @ up, up)
    # look along the horizontal direction of least spread
    _, _, Vt = np.linalg.svd(flat - flat.mean(axis=0), full_matrices=True)
    across = Vt[0] - (Vt[0] @ up) * up
    across /= max(np.linalg.norm(across), 1e-12)
    along = np.cross(up, across)
    if along @ (P.mean(axis=0) - centre) < 0:   # a fixed side: the one the points lean to
        along = -along
    el = np.radians(elevation_deg)
    direction = np.cos(el) * along + np.sin(el) * up
    # the distance at which every point lies within the view's half angle (with 15 % margin)
    right = np.cross(direction, up)
    right /= np.linalg.norm(right)
    screen_up = np.cross(right, direction)
    d = P - centre
    depth = d @ direction
    half = np.tan(np.radians(fov_y_deg) / 2.0) / 1.15
    need = np.maximum(np.abs(d @ screen_up), np.abs(d @ right) / 1.4) / half + depth
    distance = max(float(need.max()), 1e-9)
    position = centre + distance * direction
    return Eye(tuple(map(float, position)), tuple(map(float, centre)), tuple(map(float, up)))


def legend_positions(eye: Eye, points_world, count: int) -> np.ndarray:
    """(count, 3) points for the 3D legend: a column on the scene's left as the eye sees it,
    from its top down."""
    P = np.asarray(points_world, float)
    target, up = np.asarray(eye.look_target), np.asarray(eye.up)
    forward = target - np.asarray(eye.position)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    d = P - target
    left = float((d @ right).min())
    top, bottom = float((d @ up).max()), float((d @ up).min())
    step = (top - bottom) / max(count + 2, 8)
    start = target + (left - 0.25 * (top - bottom)) * right + top * up
    return start - np.arange(count)[:, None] * step * up


# -- the blueprint ----------------------------------------------------------------------------
def _so_far():
    """From the first frame up to the time cursor: for paths drawn one segment per frame."""
    return rr.VisibleTimeRange("frame", start=rr.TimeRangeBoundary.infinite(),
                               end=rr.TimeRangeBoundary.cursor_relative())


def blueprint(methods=(), eye: Eye | None = None):
    """The layout: the scene in 3D beside the image, the error plots (log10), the distance to
    the cylinder, the lock state and the trackers' events."""
    paths = ["/world/trajectory/gt"] + [method_path(m, "trajectory") for m in methods]
    eye_controls = None if eye is None else rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital, position=eye.position, look_target=eye.look_target,
        eye_up=eye.up)
    scene = rrb.Spatial3DView(name="scene (magenta: ground truth)", origin="/world",
                              eye_controls=eye_controls,
                              overrides={p: _so_far() for p in paths})
    error = rrb.TimeSeriesView(
        name="position error: log10(e / R); lines at 0.01 R and 0.1 R", origin="/plots/error",
        contents=["$origin/**", "/plots/thresholds/**"],
        axis_y=rrb.ScalarAxis(range=(np.log10(ERROR_FLOOR_R), 0.6)),
        plot_legend=rrb.PlotLegend(corner="RightBottom"))
    rotation = rrb.TimeSeriesView(name="rotation error: log10(deg)",
                                  origin="/plots/rotation_error",
                                  axis_y=rrb.ScalarAxis(range=(np.log10(ROTATION_FLOOR_DEG), 2.5)),
                                  plot_legend=rrb.PlotLegend(visible=False))
    distance = rrb.TimeSeriesView(
        name=f"signed distance to the cylinder / R (lines at +-{NEAR_R:g} R)",
        origin="/plots/cylinder_distance", contents=["$origin", "/plots/band/**"],
        plot_legend=rrb.PlotLegend(visible=False))
    lock = rrb.TimeSeriesView(
        name="lock state: a lane per method, top to bottom as in the scene's legend (up: locked, "
             "down: lost)", origin="/plots/lock", plot_legend=rrb.PlotLegend(visible=False))
    events = rrb.TextLogView(name="tracker events", origin="/events", columns=rrb.TextLogColumns(
        timeline_columns=[rrb.components.TimelineColumn("frame")],
        text_log_columns=[rrb.components.TextLogColumn("Body")]))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(scene, rrb.Horizontal(lock, events, column_shares=[3, 2]),
                         row_shares=[3, 1]),
            rrb.Vertical(rrb.Spatial2DView(name="image (orange: detected, green: true)",
                                           origin="/world/camera/gt/image"),
                         error, rotation, distance, row_shares=[4, 5, 2, 2]),
            column_shares=[5, 4],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed"),
    )
