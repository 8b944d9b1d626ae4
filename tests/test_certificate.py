"""Tests of emp_core.certificate (the sampled part; the LMIs are tested with the fits)."""

from __future__ import annotations

import numpy as np
import pytest

from emp_core.certificate import _cached_draws, _draws, _row_dots, certify
from emp_core.policy import Se3Policy
from emp_core.preprocess import preprocess
from emp_core.synthetic import generate_demo


def test_cached_draws_are_the_generator_stream():
    # the certificate reuses the draws of default_rng(seed) across calls: they must be the
    # same numbers a fresh generator gives, in the same order, and read-only
    cached = _cached_draws(3, 37, ((5, 3), (4, 3)), 3.0)
    rng = np.random.default_rng(3)
    for (K, d), got in zip(((5, 3), (4, 3)), cached, strict=True):
        for a, b in zip(got, _draws(rng, 37, K, d, 3.0), strict=True):
            np.testing.assert_array_equal(a, b)
            assert not a.flags.writeable
    # normal(scale=s) is s * standard_normal, which the sampler relies on
    g1 = np.random.default_rng(0).normal(scale=0.37, size=(9, 3))
    g2 = 0.37 * np.random.default_rng(0).standard_normal(size=(9, 3))
    np.testing.assert_array_equal(g1, g2)


@pytest.fixture(scope="module")
def policy():
    demo = preprocess(generate_demo("book_placing", seed=0))
    return Se3Policy.fit(demo, n_components=4)


def test_certify_is_repeatable_and_flags_an_unstable_matrix(policy):
    a = certify(policy, n_samples=64, seed=1)
    b = certify(policy, n_samples=64, seed=1)
    assert a.ok and b.ok
    assert a.position_vdot_max == b.position_vdot_max < 0.0
    assert a.orientation_vdot_max == b.orientation_vdot_max < 0.0
    np.testing.assert_array_equal(a.position_lmi, b.position_lmi)
    # the orientation LMIs are the DS's own, i.e. those of its stored A (bit for bit)
    Ao = np.asarray(policy.orientation.A)
    np.testing.assert_array_equal(
        a.orientation_lmi, np.linalg.eigvalsh(Ao + np.swapaxes(Ao, 1, 2))[:, -1]
    )
    # an unstable position matrix fails both the LMI and (sampled near it) Vdot
    from dataclasses import replace

    A = np.array(policy.position.A)
    A[0] = -A[0]
    bad = replace(policy, position=replace(policy.position, A=A))
    rep = certify(bad, n_samples=64, seed=1)
    assert not rep.ok
    assert rep.position_lmi[0] > 0.0
    assert any("position LMI" in f for f in rep.failures)


@pytest.mark.parametrize("d", [2, 3])
def test_row_dots_are_numpys_row_sums(d):
    rng = np.random.default_rng(d)
    A, B = rng.normal(size=(2, 50, d)) * 10.0 ** rng.uniform(-8, 8, size=(2, 50, 1))
    np.testing.assert_array_equal(_row_dots(A, B), (A * B).sum(axis=1))
    np.testing.assert_array_equal(np.sqrt(_row_dots(A, A)), np.linalg.norm(A, axis=1))
