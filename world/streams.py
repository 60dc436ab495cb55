"""Common random numbers: every random quantity of an episode comes from its own stream of the seed.

The package stream, the travel-time samples, the planning schedule and the tie order are independent children of
``SeedSequence(seed, spawn_key=(trial,))``. Travel samples are *counter-based*: the uniform behind a
flight leg is a hash of (stream key, drone, task, leg), so two policies that send the same drone to the
same package on the same seed draw the same travel time, whatever else they did before.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

_MASK = (1 << 64) - 1


def _mix(z: int) -> int:
    """SplitMix64's finaliser: a bijection of 64-bit integers with good avalanche."""
    z = (z + 0x9E3779B97F4A7C15) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def pack(a: int, b: int, c: int, d: int) -> int:
    """Four counters in one 64-bit word: a < 2^8, b < 2^12, c < 2^20, d < 2^24 (checked)."""
    if not (0 <= a < 1 << 8 and 0 <= b < 1 << 12 and 0 <= c < 1 << 20 and 0 <= d < 1 << 24):
        raise ValueError(f"counter ({a}, {b}, {c}, {d}) out of range")
    return a << 56 | b << 44 | c << 24 | d


def counter_uniform(key: int, word: int) -> float:
    """A uniform in (0, 1) that is a pure function of ``key`` and a 64-bit counter word."""
    z = _mix(_mix(key ^ word))
    return ((z >> 11) + 0.5) * (1.0 / (1 << 53))


def _mix_in_place(z: np.ndarray, scratch: np.ndarray) -> None:
    """:func:`_mix` of every element, in place (no temporaries: large blocks are memory-bound)."""
    z += np.uint64(0x9E3779B97F4A7C15)
    for shift, factor in ((30, 0xBF58476D1CE4E5B9), (27, 0x94D049BB133111EB)):
        np.right_shift(z, np.uint64(shift), out=scratch)
        z ^= scratch
        z *= np.uint64(factor)
    np.right_shift(z, np.uint64(31), out=scratch)
    z ^= scratch


def _unit(z: np.ndarray) -> np.ndarray:
    z >>= np.uint64(11)
    u = z.astype(np.float64)
    u += 0.5
    u *= 1.0 / (1 << 53)
    return u if u.ndim else u[()]


# Both below wrap around in uint64 arrays (0-d ones too), where numpy never checks an integer overflow
# (only its scalars do, and none is computed with here): no errstate needed (tests/world/test_streams.py).


def counter_uniform_words(key: int, words: np.ndarray) -> np.ndarray:
    """Vectorised ``counter_uniform(key, word)`` over an array of packed words (equal element by element)."""
    z = np.array(words, dtype=np.uint64)  # a copy, mixed in place (so a 0-d one stays an array, not a scalar)
    z ^= np.uint64(key & _MASK)
    scratch = np.empty_like(z)
    for _ in range(2):
        _mix_in_place(z, scratch)
    return _unit(z)


def counter_uniform_array(key: int, a: npt.ArrayLike, b: npt.ArrayLike) -> np.ndarray:
    """Vectorised ``counter_uniform(key, a, b)`` for integer arrays broadcast together."""
    z = np.full(np.broadcast(a, b).shape, np.uint64(key & _MASK), dtype=np.uint64)
    scratch = np.empty_like(z)
    for c in (np.asarray(a).astype(np.uint64), np.asarray(b).astype(np.uint64)):
        z ^= c
        _mix_in_place(z, scratch)
    return _unit(z)


def counter_uniform_pair(key: int, a: int, b: int) -> float:
    """``counter_uniform_array(key, a, b)`` of one pair of integers, to the same bits."""
    z = _mix(_mix((key & _MASK) ^ a) ^ b)
    return ((z >> 11) + 0.5) * (1.0 / (1 << 53))


@dataclass(frozen=True)
class EpisodeStreams:
    """The independent random streams of one trial."""

    tasks_seed: np.random.SeedSequence
    travel_key: int
    schedule_key: int
    ties_key: int

    @functools.cached_property
    def tasks(self) -> np.random.Generator:
        """The package stream (made when first read: most builders of a trial want only a key)."""
        return np.random.default_rng(self.tasks_seed)

    @classmethod
    def of(cls, seed: int, trial: int) -> EpisodeStreams:
        return cls(*_children(seed, trial))


@functools.lru_cache(maxsize=64)
def _children(seed: int, trial: int) -> tuple[np.random.SeedSequence, int, int, int]:
    """The package stream's seed and the three keys (every builder of a trial asks for them)."""
    # spawning a fourth child leaves the first three (and every earlier result) unchanged
    tasks, travel, schedule, ties = np.random.SeedSequence(seed, spawn_key=(trial,)).spawn(4)
    return (tasks, int(travel.generate_state(1, np.uint64)[0]), int(schedule.generate_state(1, np.uint64)[0]),
            int(ties.generate_state(1, np.uint64)[0]))
