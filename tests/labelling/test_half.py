"""labelling.half.to_float16: numpy's float32 -> float16 rounding, bit for bit, everywhere
(a take's stored probabilities must not change with the faster conversion)."""

import numpy as np

from romo_blender.labelling.half import to_float16


def _same_bits(x):
    want, got = x.astype(np.float16), to_float16(x)
    assert got.dtype == np.float16 and got.shape == x.shape
    nan = np.isnan(want)
    assert np.array_equal(np.isnan(got), nan)
    assert np.array_equal(got.view(np.uint16)[~nan], want.view(np.uint16)[~nan])


def test_every_float32_near_float16s_subnormals():
    # all float32 patterns from 2^-26 (rounds to 0) to 2^-13 (normal), both signs, every 7th
    lo, hi = np.float32(2.0 ** -26).view(np.uint32), np.float32(2.0 ** -13).view(np.uint32)
    u = np.arange(lo, hi, 7, dtype=np.uint32)
    _same_bits(u.view(np.float32))
    _same_bits((u | np.uint32(0x80000000)).view(np.float32))


def test_ties_edges_and_random_bits():
    sub = np.float32(2.0 ** -24)
    m = np.arange(0, 1025, dtype=np.float32)
    ties = (m + np.float32(0.5)) * sub  # exactly half-way between two float16 subnormals
    edges = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 2.0 ** -14, np.nextafter(np.float32(2.0 ** -14), 0),
                      2.0 ** -25, np.nextafter(np.float32(2.0 ** -25), 1), 65504.0, 65520.0, 1e-45, 1.0], np.float32)
    rng = np.random.default_rng(0)
    bits = rng.integers(0, 2 ** 32, 2_000_000, dtype=np.uint64).astype(np.uint32).view(np.float32)
    probs = np.exp(-rng.random((64, 79, 78)) * 60).astype(np.float32)  # a chunk's stored probabilities
    for x in (ties, -ties, m * sub, edges, bits, probs):
        _same_bits(x)
