"""Random numbers inside the compiled SSA, so that a whole block of realizations runs in one
numba call with no Python per realization.

Realization i of a coarse step is seeded, as coarseframe prescribes, from
``SeedSequence(entropy, spawn_key=(*spawn_key, i))``: :func:`seed_state` is numpy's
SeedSequence mixing and ``generate_state(4, np.uint64)`` compiled (the tests check it word for
word against numpy), because building a SeedSequence and a Generator in Python costs tens of
microseconds, as much as a small realization's simulation. Those four words seed
xoshiro256++ (Blackman and Vigna 2019; period 2^256 - 1, passes BigCrush), drawn inline, and
exponential waiting times come from numpy's own ziggurat on those words (half the cost of a
logarithm).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from coarseframe.errors import InputError

MASK = np.uint64(0xFFFFFFFF)
INIT_A, MULT_A = np.uint64(0x43B0D7E5), np.uint64(0x931E8875)
INIT_B, MULT_B = np.uint64(0x8B51F9DD), np.uint64(0x58F38DED)
MIX_L, MIX_R = np.uint64(0xCA01F9DD), np.uint64(0x4973F715)
SHIFT = np.uint64(16)
POOL = 4
"""numpy's SeedSequence constants (``numpy/random/bit_generator.pyx``), its default pool."""


def words(value: int) -> list[int]:
    """A non-negative integer as numpy's SeedSequence reads it: 32-bit words, lowest first."""
    if value < 0:
        raise InputError(f"seed entropy {value} must be a non-negative integer")
    out = [value & 0xFFFFFFFF] if value == 0 else []
    while value > 0:
        out.append(value & 0xFFFFFFFF)
        value >>= 32
    return out


def entropy_prefix(entropy: int, spawn_key: tuple[int, ...]) -> NDArray[np.uint64]:
    """The assembled entropy of ``SeedSequence(entropy, spawn_key=(*spawn_key, i))`` but for
    its last word(s), i's: the run entropy zero-padded to the pool (numpy pads whenever there
    is a spawn key), then the spawn key's words."""
    run = words(int(entropy))
    run += [0] * max(POOL - len(run), 0)
    return np.array(run + [w for key in spawn_key for w in words(int(key))], dtype=np.uint64)


@numba.njit(nogil=True, cache=True, inline="always")
def _hashmix(value: np.uint64, constant: np.uint64) -> tuple[np.uint64, np.uint64]:
    value ^= constant
    constant = (constant * MULT_A) & MASK
    value = (value * constant) & MASK
    return value ^ (value >> SHIFT), constant


@numba.njit(nogil=True, cache=True, inline="always")
def _mix(x: np.uint64, y: np.uint64) -> np.uint64:
    result = (MIX_L * x - MIX_R * y) & MASK
    return result ^ (result >> SHIFT)


@numba.njit(nogil=True, cache=True)
def seed_state(prefix: NDArray[np.uint64], index: int, state: NDArray[np.uint64]) -> None:
    """``state[:] = SeedSequence(entropy, spawn_key=(*key, index)).generate_state(4, uint64)``
    for the ``prefix`` of :func:`entropy_prefix` and 0 <= index < 2^64."""
    given, wide = prefix.size, np.uint64(index) > MASK
    entropy = np.empty(given + 1 + wide, dtype=np.uint64)
    entropy[:given] = prefix
    entropy[given] = np.uint64(index) & MASK
    if wide:
        entropy[given + 1] = np.uint64(index) >> np.uint64(32)
    pool = np.zeros(POOL, dtype=np.uint64)
    constant = INIT_A
    for i in range(POOL):
        pool[i], constant = _hashmix(entropy[i] if i < entropy.size else np.uint64(0),
                                     constant)
    for source in range(POOL):
        for target in range(POOL):
            if source != target:
                hashed, constant = _hashmix(pool[source], constant)
                pool[target] = _mix(pool[target], hashed)
    for source in range(POOL, entropy.size):
        for target in range(POOL):
            hashed, constant = _hashmix(entropy[source], constant)
            pool[target] = _mix(pool[target], hashed)
    constant = INIT_B
    for i in range(2 * POOL):
        value = pool[i % POOL] ^ constant
        constant = (constant * MULT_B) & MASK
        value = (value * constant) & MASK
        value ^= value >> SHIFT
        if i % 2 == 0:
            state[i // 2] = value
        else:
            state[i // 2] |= value << np.uint64(32)
    if state[0] == 0 and state[1] == 0 and state[2] == 0 and state[3] == 0:
        state[0] = np.uint64(1)  # the one state xoshiro cannot leave (chance 2^-256)


@numba.njit(nogil=True, cache=True, inline="always")
def _rotl(x: np.uint64, k: int) -> np.uint64:
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@numba.njit(nogil=True, cache=True, inline="always")
def next_uint64(state: NDArray[np.uint64]) -> np.uint64:
    """xoshiro256++: the next 64 random bits; ``state`` (4 words) advances in place."""
    s0, s1, s2, s3 = state[0], state[1], state[2], state[3]
    result = _rotl(s0 + s3, 23) + s0
    t = s1 << np.uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    state[0], state[1], state[2], state[3] = s0, s1, s2, _rotl(s3, 45)
    return result


@numba.njit(nogil=True, cache=True, inline="always")
def uniform(state: NDArray[np.uint64]) -> float:
    """Uniform on [0, 1), 53 random bits (numpy's ``random()`` construction)."""
    return float(next_uint64(state) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


def _ziggurat_tables() -> tuple[NDArray[np.uint64], NDArray[np.float64], NDArray[np.float64]]:
    """Marsaglia and Tsang's 256-layer ziggurat for the standard exponential (J. Stat. Softw.
    5(8), 2000), for 53-bit integers as numpy draws them: thresholds ``k``, widths ``w`` and
    densities ``f`` per layer."""
    right, area, scale = 7.69711747013104972, 3.949659822581572e-3, 2.0**53
    k, w, f = np.zeros(256, np.uint64), np.zeros(256), np.zeros(256)
    q = area / math.exp(-right)
    k[0], w[0], w[255] = np.uint64(right / q * scale), q / scale, right / scale
    f[0], f[255] = 1.0, math.exp(-right)
    edge = previous = right
    for i in range(254, 0, -1):
        edge = -math.log(area / edge + math.exp(-edge))
        k[i + 1] = np.uint64(edge / previous * scale)
        previous = edge
        f[i], w[i] = math.exp(-edge), edge / scale
    return k, w, f


_K, _W, _F = _ziggurat_tables()
_RIGHT = 7.69711747013104972


@numba.njit(nogil=True, cache=True, inline="always")
def _exponential(bits, source) -> float:
    """A standard exponential by the ziggurat from 64-bit words ``bits(source)``, the way
    numpy's ``standard_exponential`` does it (the tests check it against numpy's on the same
    words): 99% of draws take one word and no logarithm."""
    while True:
        word = bits(source) >> np.uint64(3)
        layer = word & np.uint64(0xFF)
        word >>= np.uint64(8)
        x = float(word) * _W[layer]
        if word < _K[layer]:
            return x
        if layer == 0:
            return _RIGHT - math.log1p(-float(bits(source) >> np.uint64(11))
                                       * (1.0 / 9007199254740992.0))
        u = float(bits(source) >> np.uint64(11)) * (1.0 / 9007199254740992.0)
        if (_F[layer - 1] - _F[layer]) * u + _F[layer] < math.exp(-x):
            return x


@numba.njit(nogil=True, cache=True, inline="always")
def exponential(state: NDArray[np.uint64]) -> float:
    """A standard exponential from the xoshiro256++ ``state``."""
    return _exponential(next_uint64, state)
