r"""Floquet multipliers of a step map's fixed point and the stability verdict they
give: the eigenvalues of the map's Jacobian at the fixed point. One is about 0
(the direction along the flow, which the section removes); the gait is stable
when all others lie inside the unit circle. The one home of that test
([`unstable_count`][]) and of its wording ([`stability_verdict`][]).
"""

from __future__ import annotations

import numpy as np


def floquet_multipliers(jac) -> np.ndarray:
    """Eigenvalues of dP/du (`jac (..., n, n)`), largest modulus first along the
    last axis: the Floquet multipliers of a fixed point."""
    m = np.linalg.eigvals(np.asarray(jac))
    return np.take_along_axis(m, np.argsort(-np.abs(m), axis=-1), -1)


def multiplier_pairs(m) -> list:
    """Multipliers as [re, im] pairs of floats (the results' JSON form)."""
    return [[float(z.real), float(z.imag)] for z in m]


def unstable_count(m) -> int:
    """Multipliers outside the unit circle, the flow's (the smallest) left out."""
    return int(np.sum(np.abs(np.asarray(m)[:-1]) > 1.0))


def stability_verdict(moduli, converged: bool = True) -> str:
    """The stability of a fixed point in words, from its multipliers' moduli
    (largest first; the smallest is the flow's)."""
    if not converged:
        return "none (Newton did not converge: no fixed point, no multipliers)"
    n = unstable_count(moduli)
    if n == 0:
        return (f"stable (every multiplier but the flow's inside the unit circle; "
                f"largest modulus {moduli[0]:.4g})")
    return (f"unstable ({n} multiplier{'s' if n > 1 else ''} outside the unit circle; "
            f"largest modulus {moduli[0]:.4g})")


def map_multipliers(jf_u):
    """Eigenvalues of dP/du from dF/du = dP/du - I, largest modulus first."""
    return floquet_multipliers(jf_u + np.eye(jf_u.shape[0]))
