"""Tag textures generated at run time decode, with the right ids and corner order, by the
upstream AprilTag detector."""

import numpy as np
import pytest

from render.errors import RenderError
from render.textures import ground_texture, tag_image
from scenes.model import TAG_FAMILIES

from .conftest import detect_tags


@pytest.mark.parametrize("family", sorted(TAG_FAMILIES))
def test_generated_tags_decode_upright_with_libapriltag_corner_order(family):
    black, total = TAG_FAMILIES[family]
    for tag_id in (0, 3, 17):
        img = tag_image(family, tag_id)
        assert img.shape == (total, total)
        assert np.all(img[0] == 255) and np.all(img[1, 1:-1] == 0)  # white border, black frame
        k = 16
        big = np.kron(img, np.ones((k, k), np.uint8))
        big = np.pad(big, 3 * k, constant_values=255)
        found = detect_tags(big, family)
        assert set(found) == {tag_id}
        # black-square corners of the upright image: bottom-left, bottom-right, top-right, top-left
        lo, hi = 3 * k + k * (total - black) // 2 - 0.5, 3 * k + k * (total + black) // 2 - 0.5
        expect = np.array([[lo, hi], [hi, hi], [hi, lo], [lo, lo]])
        assert np.allclose(found[tag_id]["corners"], expect, atol=1.0)


def test_unknown_family_or_id_is_refused():
    with pytest.raises(RenderError, match="family"):
        tag_image("tagCircle21h7", 0)
    with pytest.raises(RenderError, match="not in tag16h5"):
        tag_image("tag16h5", 999)


@pytest.mark.parametrize("kind", ["checker", "noise", "plain"])
def test_ground_textures_stay_within_the_albedo_range_and_are_seeded(kind):
    a = ground_texture(kind, (0.2, 0.6), 16, seed=3)
    b = ground_texture(kind, (0.2, 0.6), 16, seed=3)
    assert np.array_equal(a, b)
    assert a.min() >= 0.2 - 0.1 and a.max() <= 0.6 + 0.1
