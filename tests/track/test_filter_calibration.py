"""The filter's covariance is calibrated, checked statistically on fixed seeds (slow suite).

On the motions where the benchmark (``python -m eval.bench.motions``) measures it calibrated,
the true position lies inside the 95 % ellipsoid on 90-98 % of frames, and few frames are far
off. The motions it does not yet meet (README, "Known limits") are not asserted here.
"""

import pytest

from eval.bench.motions import benchmark_rows

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("motion", ["radial-slow", "rest-leave"])
def test_the_95_percent_ellipsoid_holds_the_truth_on_90_to_98_percent_of_frames(motion):
    rows = benchmark_rows(["rieck"], [motion], (1e-5, 5e-5), runs=10, frames=200, layouts=2,
                          seed=1)
    for row in rows:
        if row["motion"] != motion:
            continue
        assert 0.90 <= row["coverage95"] <= 0.98, row
        assert row["frames_over_0.1R"] <= 0.05, row
