"""Gaussian noise that is a pure function of (vehicle seed, step counter): counter-based.

Each vehicle's turbulence and GPS error depend on its own seed only, not on how many other
vehicles share the process or in which order they were built. The generator is SplitMix64
over ``mix(seed) + counter·64 + k``, turned into (nearly) normal numbers; it is vectorised
over vehicles.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

U64 = npt.NDArray[np.uint64]
FloatArr = npt.NDArray[np.float64]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def splitmix64(x: U64) -> U64:
    z = x + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    out: U64 = z ^ (z >> np.uint64(31))
    return out


def mix_seeds(seeds: npt.ArrayLike) -> U64:
    """Per-vehicle keys from integer seeds (any Python ints, taken modulo 2**64)."""
    raw = np.array([int(s) % (1 << 64) for s in np.ravel(seeds)], dtype=np.uint64)
    return splitmix64(raw)


def normals(keys: U64, counter: int, k: int) -> FloatArr:
    """``(len(keys), k)`` approximately standard normals for step ``counter`` (k <= 64).

    Each is the Irwin–Hall sum of the four 16-bit quarters of one 64-bit hash, rescaled to
    unit variance: Gaussian to a few per cent, tails cut at 3.5 sigma, and cheap.
    """
    offs = np.arange(k, dtype=np.uint64) + np.uint64((counter * 64) % (1 << 64))
    bits = splitmix64(keys[:, None] + offs[None, :])
    mask = np.uint64(0xFFFF)
    total = (bits & mask) + ((bits >> np.uint64(16)) & mask)
    total += ((bits >> np.uint64(32)) & mask) + (bits >> np.uint64(48))
    out: FloatArr = total.astype(np.float64) * _SCALE - _SHIFT
    return out


# four uniforms on 0..65535: mean 4 * 32767.5, variance 4 * (65536**2 - 1) / 12
_SCALE = 1.0 / np.sqrt(4.0 * (65536.0**2 - 1.0) / 12.0)
_SHIFT = 4.0 * 32767.5 * _SCALE
