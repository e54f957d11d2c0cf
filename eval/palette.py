"""The colours of the project's pictures: the rerun recording and the report's plots share them.

The ground truth has one fixed, bold colour everywhere (:data:`GROUND_TRUTH`). Each method has one
colour in every picture of a run, from :func:`method_colours`: the built-in methods have fixed
colours (a method keeps its colour from run to run, whatever else ran beside it; ``+smooth`` is a
lighter shade of its method's), any other method takes the next unused colour, by name. Colours
are (r, g, b) or (r, g, b, a) tuples of 0-255 integers; :func:`mpl` turns one into matplotlib's
0-1 floats.
"""

from __future__ import annotations

import colorsys

#: The ground truth: camera, frustum, path and plots. No method colour is near it.
GROUND_TRUTH = (255, 0, 255)
TAGS = (235, 235, 235)
CYLINDER = (150, 150, 150, 120)
#: The weak direction u of the cosines, drawn at the true camera near the cylinder.
WEAK_DIRECTION = (255, 230, 0)
#: Detected tag centres and outlines in the image; the ground truth's projections of the tags.
DETECTIONS = (255, 170, 0)
PROJECTIONS = (0, 230, 120)
#: Threshold lines in the plots (0.01 R, 0.1 R, the 0.05 R band).
THRESHOLD = (170, 170, 170)

#: The methods' colours (matplotlib's tab20 without its pinks and greys, dark before light).
METHOD_PALETTE = (
    (31, 119, 180), (174, 199, 232),    # blue, light blue
    (255, 127, 14), (255, 187, 120),    # orange, light orange
    (44, 160, 44), (152, 223, 138),     # green, light green
    (214, 39, 40), (255, 152, 150),     # red, light red
    (148, 103, 189), (197, 176, 213),   # purple, light purple
    (140, 86, 75), (196, 156, 148),     # brown, light brown
    (188, 189, 34), (219, 219, 141),    # olive, light olive
    (23, 190, 207), (158, 218, 229),    # cyan, light cyan
)

#: Fixed colours (indices into METHOD_PALETTE) of the built-in methods a run shows by default.
FIXED = {
    "rieck": 0, "rieck+smooth": 1, "rieck-rules": 2, "rieck-rules+smooth": 3,
    "rieck-basic": 4, "grunert": 6, "grunert+cv": 7, "grunert-lock": 8, "gao-chen+cv": 10,
    "gao-chen+cv+hold": 11, "poselib": 14, "poselib+cv": 15, "opencv-p3p": 12,
}


def _extra_colour(k: int) -> tuple[int, int, int]:
    """The k-th colour beyond the palette: hues a golden angle apart, away from magenta."""
    h = (0.07 + 0.381966 * k) % 1.0
    if 0.78 < h < 0.95:                 # the ground truth's magenta
        h = (h + 0.2) % 1.0
    r, g, b = colorsys.hsv_to_rgb(h, 0.75, 0.9)
    return int(255 * r), int(255 * g), int(255 * b)


def method_colours(names) -> dict[str, tuple[int, int, int]]:
    """{name: (r, g, b)} for ``names``: fixed colours for the built-in methods, the unused ones
    (then more, generated) for the others in sorted order. Distinct for distinct names."""
    names = list(dict.fromkeys(names))
    out = {n: METHOD_PALETTE[FIXED[n]] for n in names if n in FIXED}
    free = [c for c in METHOD_PALETTE if c not in out.values()]
    extra = 0
    for n in sorted(n for n in names if n not in out):
        if free:
            out[n] = free.pop(0)
        else:
            while (c := _extra_colour(extra)) in out.values():
                extra += 1
            out[n] = c
            extra += 1
    return {n: out[n] for n in names}


def with_alpha(colour, alpha: int) -> tuple[int, int, int, int]:
    return (*colour[:3], int(alpha))


def mpl(colour) -> tuple[float, ...]:
    """A 0-255 colour as matplotlib's 0-1 floats."""
    return tuple(c / 255.0 for c in colour)
