"""The stability verdict and the continuation's event classifier on constructed
multipliers, where the answer is known without a rollout: Jacobians built from
chosen eigenvalues (a similarity transform of a block-diagonal matrix), so that
a verdict that is always "stable" or a classifier that always answers None
fails here."""

import numpy as np
import pytest

from jaxwalk.internal import (
    branch_event,
    floquet_multipliers,
    stability_verdict,
    unstable_count,
)


def _jacobian(eigs, seed=0):
    """A real 5 x 5 matrix with eigenvalues `eigs` (complex ones in conjugate
    pairs: a rotation-scaling block each), in a random basis."""
    blocks, k = [], 0
    eigs = list(eigs)
    while k < len(eigs):
        z = complex(eigs[k])
        if abs(z.imag) > 0:
            blocks.append(np.array([[z.real, -z.imag], [z.imag, z.real]]))
            k += 2
        else:
            blocks.append(np.array([[z.real]]))
            k += 1
    n = sum(len(b) for b in blocks)
    d = np.zeros((n, n))
    i = 0
    for b in blocks:
        d[i:i + len(b), i:i + len(b)] = b
        i += len(b)
    s = np.random.default_rng(seed).normal(size=(n, n)) + 3 * np.eye(n)
    return s @ d @ np.linalg.inv(s)


def test_multipliers_are_the_eigenvalues_largest_first():
    eigs = [0.5 + 0.6j, 0.5 - 0.6j, -0.9, 0.2, 1e-9]
    m = floquet_multipliers(_jacobian(eigs))
    np.testing.assert_allclose(np.abs(m), sorted(np.abs(eigs), reverse=True), atol=1e-9)
    assert np.abs(m[-1]) < 1e-8  # the flow's: the smallest


@pytest.mark.parametrize("eigs, n_out, word", [
    ([0.7, -0.5, 0.3j, -0.3j, 0.0], 0, "stable"),
    ([1.2, 0.5, 0.3j, -0.3j, 0.0], 1, "unstable (1 multiplier"),
    ([-1.3, 0.5, 1.1j, -1.1j, 0.0], 3, "unstable (3 multipliers"),
    ([0.99, 0.8, 0.7, 0.6, 0.5], 0, "stable"),  # close to the circle, inside
])
def test_stability_verdict(eigs, n_out, word):
    m = floquet_multipliers(_jacobian(eigs))
    assert unstable_count(m) == n_out
    verdict = stability_verdict(np.abs(m))
    assert verdict.startswith(word) and f"{np.abs(m)[0]:.4g}" in verdict
    assert stability_verdict(np.abs(m), converged=False).startswith("none")


def test_the_smallest_multiplier_is_the_flows_and_not_counted():
    # largest first: the last is the flow's (near 0 on a true gait), whatever it is
    assert unstable_count(np.array([2.0, 1.8, 1.6, 1.5])) == 3


TANGENT = np.array([0.1, 0.2, 0.5])  # the parameter's component last, > 0


@pytest.mark.parametrize("before, after, event", [
    ([0.9, 0.5, 0.0], [1.1, 0.5, 0.0], "fold"),             # a real multiplier through +1
    ([-0.9, 0.5, 0.0], [-1.1, 0.5, 0.0], "period doubling"),  # through -1
    ([0.6 + 0.7j, 0.6 - 0.7j, 0.0], [0.7 + 0.8j, 0.7 - 0.8j, 0.0], "torus"),  # a pair
    ([1.1, 0.5, 0.0], [0.9, 0.5, 0.0], "fold"),             # stability regained
    ([0.9, 0.5, 0.0], [0.95, 0.5, 0.0], None),              # nothing crossed
])
def test_event_classifier(before, after, event):
    m_prev, m = np.array(before, complex), np.array(after, complex)
    assert branch_event(TANGENT, TANGENT, 0.5, m, m_prev) == event


def test_a_turn_in_the_parameter_is_a_fold():
    m = np.array([0.9, 0.5, 0.0], complex)
    turned = TANGENT * np.array([1, 1, -1])
    assert branch_event(TANGENT, turned, 0.5, m, m) == "fold"
    # past the target (w >= 1) the turn is the end of the branch, not a fold
    assert branch_event(TANGENT, turned, 1.0, m, m) is None
