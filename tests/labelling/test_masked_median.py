"""masked_median (the labelling's per-frame centre, shared with training) gives
np.nanmedian's values bit for bit: frames of every count of real points (none, one, odd,
even), ties, NaN coordinates inside the mask, float32 and float64."""

import numpy as np

from romo_blender.dev.benchmarks.label_baselines import nanmedian_centre as _nanmedian
from romo_blender.labelling.networks import masked_median


def test_masked_median_is_nanmedians_bits():
    rng = np.random.default_rng(0)
    for it in range(300):
        B, P = int(rng.integers(1, 40)), int(rng.integers(1, 90))
        dtype = np.float32 if it % 2 else np.float64
        p = (rng.standard_normal((B, P, 3)) * rng.choice([0.01, 1.0, 100.0])).astype(dtype)
        if it % 3 == 0:
            p = np.round(p, 1)  # ties
        if it % 4 == 0:
            p[rng.random(p.shape) < 0.2] = np.nan
        m = rng.random((B, P)) < rng.random()
        m[0] = False  # an empty frame: 0
        assert np.array_equal(masked_median(p, m), _nanmedian(p, m)), (it, B, P)


def test_masked_median_of_no_points():
    assert np.array_equal(masked_median(np.zeros((4, 0, 3), np.float32), np.zeros((4, 0), bool)),
                          np.zeros((4, 3), np.float32))
