"""The policies' inner loops as scalar kernels: one source, two ways to run it.

A hub's turn at the default size handles arrays of about 8 x 5, where a numpy call costs more than the
arithmetic: there the kernels run in the interpreter, on lists. For large turns (``COMPILE_FROM``
(drone, package) pairs and more) they run compiled by numba when it is installed (the ``fast`` extra),
on arrays. Both ways execute the same operations in the same order, so they give the same bits
(tested); which one runs is only a matter of speed. ``MRTA_KERNELS=python`` (or ``numba``) forces one
way for every size; numba is imported only when a large turn first needs it. A hub's own drones share
one row of p: IBR (welfare max) and EDD then scan a ranking instead (:func:`ranks`), interpreted at
every size and whatever ``MRTA_KERNELS`` says, with the kernels' answer (tested).

Arguments are flat: ``p[i * m + k]`` is drone i's success probability on package k (m packages).
"""

from __future__ import annotations

import operator
import os
from collections.abc import Callable
from typing import Literal

import numpy as np

COMPILE_FROM = 400
_MODES = ("auto", "python", "numba")
MODE = os.environ.get("MRTA_KERNELS", "auto")


def ibr_respond(p, claim_best, claim_fail, x, use_max, other) -> None:
    """Algorithm 1's sequential best responses of drones 0..n-1, in place on ``x`` (column or -1).
    ``other`` is scratch of length m: the others' best p (welfare max) or their joint failure."""
    n = len(x)
    m = len(other)
    for i in range(n):
        if use_max:
            other[:] = claim_best  # a slice: one call in the interpreter, a copy loop compiled
            for j in range(n):
                k = x[j]
                if j != i and k >= 0 and p[j * m + k] > other[k]:
                    other[k] = p[j * m + k]
        else:
            other[:] = claim_fail
            for j in range(n):
                k = x[j]
                if j != i and k >= 0:
                    other[k] *= 1.0 - p[j * m + k]
        row = i * m
        best, gain = -1, 0.0
        for k in range(m):
            g = p[row + k] - other[k] if use_max else p[row + k] * other[k]
            if g > gain:  # idle unless strictly positive; the first of equal gains
                best, gain = k, g
        x[i] = best


def edd_respond(p, deadlines, free, x) -> None:
    """Each drone in turn takes the free, reachable package of earliest deadline (the first of equal
    ones), in place on ``x`` (preset to -1) and ``free``."""
    n = len(x)
    m = len(free)
    for i in range(n):
        row = i * m
        best = -1
        for k in range(m):
            if free[k] and p[row + k] > 0.0 and (best < 0 or deadlines[k] < deadlines[best]):
                best = k
        if best >= 0:
            x[i] = best
            free[best] = False


def ibr_respond_alone(p, claim_best, claim_fail, use_max) -> int:
    """:func:`ibr_respond` of a lone drone (no other drone of its hub chooses): its first package of
    largest positive gain over the claims alone, else -1."""
    gains = list(map(operator.sub, p, claim_best) if use_max else map(operator.mul, p, claim_fail))
    best = max([0.0, *gains])  # 0.0 first: a NaN gain is passed over, as the kernel's comparisons pass it
    return gains.index(best) if best > 0.0 else -1


def edd_respond_alone(p, deadlines, claim_fail) -> int:
    """:func:`edd_respond` of a lone drone: the unclaimed (joint failure 1), reachable package of
    earliest deadline (the first of equal ones), else -1."""
    reachable = [k for k, (v, f) in enumerate(zip(p, claim_fail)) if v > 0.0 and not f < 1.0]
    return min(reachable, key=deadlines.__getitem__) if reachable else -1


def ranks(n: int, m: int) -> bool:
    """Whether n drones sharing one row of m packages are scanned faster by a ranking (the one-row
    scans below) than by the kernels: from three drones, or from 16 packages (measured)."""
    return n > 2 or m > 15


def shared_row(p: list[float], n: int, m: int) -> list[float] | None:
    """The row of m packages that all n drones of flat ``p`` share (a hub's own drones), when a
    ranked scan of it pays (:func:`ranks`); else None."""
    row = p[:m]
    return row if ranks(n, m) and row * n == p else None


def ibr_respond_one_row(p, claim_best, x) -> None:
    """:func:`ibr_respond` under welfare ``max`` when every drone has the same row ``p`` (a hub's own
    drones): a package another of them chooses is worth nothing more to a drone (p - max(best, p) is
    not positive), and any other k is worth p[k] - claim_best[k], the same for all. So each drone in
    turn takes the first package of largest positive worth that no other drone chooses: the same
    choices in a scan of the ranked packages instead of n * (n + m) steps."""
    m = len(p)
    worth = list(map(operator.sub, p, claim_best))
    ranked = sorted([k for k in range(m) if worth[k] > 0.0], key=worth.__getitem__, reverse=True)  # stable
    chosen = [0] * m
    for k in x:
        if k >= 0:
            chosen[k] += 1
    for i in range(len(x)):
        k = x[i]
        if k >= 0:
            chosen[k] -= 1
        best = -1
        for k in ranked:
            if not chosen[k]:
                best = k
                chosen[k] = 1
                break
        x[i] = best


def edd_respond_one_row(p, deadlines, free, x) -> None:
    """:func:`edd_respond` when every drone has the same row ``p``: drone i takes the i-th free,
    reachable package by deadline (the first of equal ones)."""
    ranked = sorted([k for k in range(len(p)) if free[k] and p[k] > 0.0], key=deadlines.__getitem__)
    for i, k in zip(range(len(x)), ranked):
        x[i] = k


class Kernel:
    def __init__(self, python: Callable[..., None]) -> None:
        self.python = python
        self._compiled: Callable[..., None] | Literal[False] | None = None  # False: numba is missing

    def compiled(self) -> Callable[..., None] | None:
        """The numba-compiled kernel, or None when numba is not installed."""
        if self._compiled is None:
            try:
                import numba
            except ImportError:
                self._compiled = False
            else:
                self._compiled = numba.njit(cache=True)(self.python)
        return self._compiled or None

    def pick(self, pairs: int) -> Callable[..., None] | None:
        """The compiled kernel if this size is worth it (and it exists), else None (run ``python``)."""
        mode = MODE
        if mode == "auto" and pairs < COMPILE_FROM or mode == "python":
            return None
        if mode not in _MODES:
            raise ValueError(f"MRTA_KERNELS must be one of {', '.join(_MODES)}, not {mode!r}")
        compiled = self.compiled()
        if compiled is None and mode == "numba":  # asked for explicitly: say it is missing
            raise RuntimeError("MRTA_KERNELS=numba but numba is not installed (pip install 'mrta[fast]')")
        return compiled


IBR = Kernel(ibr_respond)
EDD = Kernel(edd_respond)


def flat(a: np.ndarray) -> np.ndarray:
    # writable always: to numba a read-only array is another type, so a kernel would be compiled (or
    # loaded) twice, once for a hub's shared read-only rows and once for arrays made for a turn
    return np.require(a, dtype=np.float64, requirements=("C", "W")).reshape(-1)
