"""float32 -> float16 as numpy's astype rounds it (nearest, ties to even), without its slow
path: numpy takes ~60 ns an entry for results in float16's subnormal range (below 2^-14),
~3 ns elsewhere. A take's stored probabilities are mostly that small (storing one 256-frame
chunk's took ~80 ms of the labelling's ~1 s). Below 2^-14 a float16 is m * 2^-24, m = 0..1024,
and its bits are m itself (1024 = 0x0400 is the smallest normal): so those entries are
rounded in float32 (x * 2^24 is exact, np.rint ties to even) and written as bits."""

import numpy as np

_SMALLEST_NORMAL = np.float32(2.0 ** -14)
_SUBNORMAL_SCALE = np.float32(2.0 ** 24)


def to_float16(x: np.ndarray) -> np.ndarray:
    """``x.astype(np.float16)``, bit for bit (tests/labelling/test_half.py), faster where
    many entries are tiny."""
    x = np.asarray(x, dtype=np.float32)
    mag = np.abs(x)
    tiny = mag < _SMALLEST_NORMAL  # NaN compares False: it takes astype's path
    bits = np.where(tiny, np.float32(0), x).astype(np.float16).view(np.uint16)
    # every entry's subnormal bits, kept where tiny (elementwise passes, no gathers; fmin: NaN
    # entries take 2^-14 here, not a cast warning)
    sub = np.rint(np.fmin(mag, _SMALLEST_NORMAL) * _SUBNORMAL_SCALE).astype(np.uint16)
    sub |= np.signbit(x).astype(np.uint16) << np.uint16(15)
    return np.where(tiny, sub, bits).view(np.float16)
