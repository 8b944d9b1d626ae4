"""Tests of emp_core.ds.certificate (the sampled part; the LMIs are tested with the fits)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from emp_core.data.preprocess import preprocess
from emp_core.data.synthetic import generate_demo
from emp_core.ds.certificate import _cached_draws, _draws, _row_dots, certify
from emp_core.ds.lpvds import LpvDs
from emp_core.ds.policy import Se3Policy
from emp_core.ds.quaternion_ds import QuaternionDs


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
    # the orientation LMIs are the DS's own, i.e. those of its stored A and P (bit for bit)
    PAo = np.asarray(policy.orientation.P)[None] @ np.asarray(policy.orientation.A)
    np.testing.assert_array_equal(
        a.orientation_lmi, np.linalg.eigvalsh(PAo + np.swapaxes(PAo, 1, 2))[:, -1]
    )
    # an unstable position matrix fails both the LMI and (sampled near it) Vdot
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


class _OffTargetLpvDs(LpvDs):
    """A position DS whose stored A, P and attractor are the certified ones (the LMIs hold)
    but whose evaluation converges to ``attractor + offset`` [m]: the implementation does
    not evaluate what the LMIs certify (what the sampled check is there for)."""

    offset = np.array([0.05, 0.0, 0.0])

    def _velocities(self, X):
        return super()._velocities(X - self.offset)


class _OffTargetQuaternionDs(QuaternionDs):
    """The orientation twin: chart velocities converging to ``offset`` [rad], not to 0."""

    offset = np.array([0.0, 0.0, 0.1])

    def _chart_velocities(self, Z):
        return super()._chart_velocities(Z - self.offset)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_policy_that_passes_the_lmis_but_not_the_sampled_vdot_is_flagged(policy, seed):
    pos, ori = policy.position, policy.orientation
    # control: the same subclasses with a zero offset certify
    on_target = replace(
        policy,
        position=type("OnTarget", (_OffTargetLpvDs,), {"offset": np.zeros(3)})(
            pos.mixture, pos.A, pos.attractor, pos.P
        ),
        orientation=type("OnTargetQ", (_OffTargetQuaternionDs,), {"offset": np.zeros(3)})(
            ori.mixture, ori.A, ori.attractor
        ),
    )
    assert certify(on_target, n_samples=400, seed=seed).ok
    # position: every LMI holds (the same A and P), the sampled Vdot does not
    bad = replace(policy, position=_OffTargetLpvDs(pos.mixture, pos.A, pos.attractor, pos.P))
    rep = certify(bad, n_samples=400, seed=seed)
    assert np.all(rep.position_lmi < -1e-6) and np.all(rep.orientation_lmi < -1e-6)
    assert not rep.ok and rep.position_vdot_max > 0.0
    assert rep.failures == (
        f"sampled position Vdot not negative (max Vdot/|e|^2 = {rep.position_vdot_max:.3g})",
    )
    # orientation: the same with the chart velocities
    bad = replace(policy, orientation=_OffTargetQuaternionDs(ori.mixture, ori.A, ori.attractor))
    rep = certify(bad, n_samples=400, seed=seed)
    assert np.all(rep.position_lmi < -1e-6) and np.all(rep.orientation_lmi < -1e-6)
    assert not rep.ok and rep.orientation_vdot_max > 0.0
    assert rep.failures == (
        f"sampled orientation Vdot not negative (max Vdot/|z|^2 = {rep.orientation_vdot_max:.3g})",
    )


def test_lmis_are_checked_against_the_margin(policy):
    pos_lmi = policy.position.lmi_max_eigenvalues()
    ori_lmi = np.asarray(policy.orientation.lmi_max_eigenvalues)
    assert certify(policy, n_samples=64).ok
    # a margin between the smallest and the largest |eigenvalue|: some Gaussians fail it
    for lmi, name in ((pos_lmi, "position"), (ori_lmi, "orientation")):
        margin = float(np.median(-lmi))
        flagged = np.flatnonzero(lmi > -margin).tolist()
        assert 0 < len(flagged) < lmi.size
        rep = certify(policy, n_samples=64, margin=margin)
        assert not rep.ok
        assert f"{name} LMI violated for Gaussian(s) {flagged}" in rep.failures
        np.testing.assert_array_equal(rep.position_lmi, certify(policy, n_samples=64).position_lmi)


def test_indefinite_p_and_non_finite_parameters_are_flagged(policy):
    pos = policy.position
    # the internal constructor does not check P (its callers do): the certificate does
    neg = LpvDs._trusted(pos.mixture, np.asarray(pos.A), np.asarray(pos.attractor), -pos.P)
    rep = certify(replace(policy, position=neg), n_samples=64)
    assert not rep.ok and "P is not positive definite" in rep.failures
    nan_att = np.asarray(pos.attractor).copy()
    nan_att[1] = np.nan
    nan = LpvDs._trusted(pos.mixture, np.asarray(pos.A), nan_att, np.asarray(pos.P))
    rep = certify(replace(policy, position=nan), n_samples=64)
    assert not rep.ok and rep.failures == ("non-finite parameters",)
    assert rep.n_samples == 0 and np.isnan(rep.position_vdot_max)


def _min_mahalanobis(mixture, X):
    """(N,) smallest Mahalanobis distance of the rows of X to the mixture's Gaussians."""
    inv = np.linalg.inv(mixture.covariances)
    D = X[:, None, :] - mixture.means[None]
    return np.sqrt(np.einsum("nki,kij,nkj->nk", D, inv, D).min(axis=1))


class _WrongAwayFromTheDataDs(LpvDs):
    """Evaluates the certified DS near the Gaussians, but a diverging field (-f) farther than
    5.5 sigma from all of them: a defect only the samples at the scale of the whole mixture
    around the attractor can show (those around the Gaussians lie within 3 sqrt(3) sigma)."""

    def _velocities(self, X):
        F = super()._velocities(X)
        far = _min_mahalanobis(self.mixture, X) > 5.5
        F[far] = -F[far]
        return F


def test_a_defect_away_from_the_gaussians_is_found_by_the_samples_around_the_attractor(policy):
    pos = policy.position
    bad = replace(
        policy, position=_WrongAwayFromTheDataDs(pos.mixture, pos.A, pos.attractor, pos.P)
    )
    rep = certify(bad, n_samples=400, seed=0)
    assert np.all(rep.position_lmi < -1e-6)
    assert not rep.ok and rep.position_vdot_max > 0.0
    assert rep.failures[0].startswith("sampled position Vdot not negative")


class _UndefinedOutsideTheChartDs(QuaternionDs):
    """The certified orientation DS, undefined (NaN) outside the chart's domain |z| >= pi/2
    (where the chart stops being a chart)."""

    def _chart_velocities(self, Z):
        out = super()._chart_velocities(Z)
        out[np.linalg.norm(Z, axis=1) >= 0.5 * np.pi] = np.nan
        return out


def test_orientation_samples_stay_inside_the_chart(policy):
    ori = policy.orientation
    # the draws reach outside the chart (3 sigma of wide orientation Gaussians, the
    # attractor samples at the mixture's scale): the certificate pulls them in to |z| = 1.5
    undefined = _UndefinedOutsideTheChartDs(ori.mixture, ori.A, ori.attractor)
    wide = replace(ori.mixture, covariances=np.asarray(ori.mixture.covariances) * 50.0)
    undefined_wide = _UndefinedOutsideTheChartDs(wide, ori.A, ori.attractor)
    for ds in (undefined, undefined_wide):
        rep = certify(replace(policy, orientation=ds), n_samples=400, seed=0)
        assert rep.ok, rep.failures
        assert np.isfinite(rep.orientation_vdot_max) and rep.orientation_vdot_max < 0.0


# ------------------------------------------------------------------ certified rates


def _generalized_rate(A, P):
    """min_k of the largest alpha with A_k^T P + P A_k <= -2 alpha P (scipy's generalized
    symmetric eigenproblem, independent of the certificate's change of variables)."""
    from scipy.linalg import eigh

    return min(-0.5 * eigh(Ak.T @ P + P @ Ak, P, eigvals_only=True)[-1] for Ak in A)


def test_certified_rates_are_reported_and_equal_the_generalized_eigenvalues(policy):
    rep = certify(policy, n_samples=64)
    pos, ori = policy.position, policy.orientation
    assert rep.ok
    # Se3Policy.fit claims rates from the demo's duration: both positive and certified
    assert rep.position_rate_required == pos.rate > 0.0
    assert rep.orientation_rate_required == ori.rate > 0.0
    assert rep.position_rate >= pos.rate and rep.orientation_rate >= ori.rate
    # the claims are 1/T (orientation) and 0.1/T (position), T the demo's duration
    T = preprocess(generate_demo("book_placing", seed=0)).duration
    assert ori.rate == pytest.approx(1.0 / T) and pos.rate == pytest.approx(0.1 / T)
    assert rep.position_rate == pytest.approx(
        _generalized_rate(np.asarray(pos.A), np.asarray(pos.P)), rel=1e-9
    )
    assert rep.orientation_rate == pytest.approx(
        _generalized_rate(np.asarray(ori.A), np.asarray(ori.P)), rel=1e-9
    )
    assert "rate pos" in rep.summary()


def test_a_policy_claiming_a_rate_it_does_not_have_is_flagged(policy):
    rep = certify(policy, n_samples=64)
    pos, ori = policy.position, policy.orientation
    # the internal constructors take the claimed rate on trust: the certificate checks it
    for factor, flagged in ((0.99, False), (1.01, True)):
        claim = factor * rep.position_rate
        over = LpvDs._trusted(
            pos.mixture, np.asarray(pos.A), np.asarray(pos.attractor), np.asarray(pos.P), claim
        )
        r = certify(replace(policy, position=over), n_samples=64)
        msg = f"position rate {rep.position_rate:.4g} 1/s below the claimed {claim:.4g} 1/s"
        assert (msg in r.failures) is flagged and r.ok is not flagged
        # the LMIs themselves still hold: only the rate is wrong
        np.testing.assert_array_equal(r.position_lmi, rep.position_lmi)

        claim = factor * rep.orientation_rate
        over_q = QuaternionDs._trusted(
            ori.mixture,
            np.asarray(ori.A),
            np.asarray(ori.attractor),
            np.asarray(ori.lmi_max_eigenvalues),
            np.asarray(ori.P),
            claim,
        )
        r = certify(replace(policy, orientation=over_q), n_samples=64)
        msg = f"orientation rate {rep.orientation_rate:.4g} 1/s below the claimed {claim:.4g} 1/s"
        assert (msg in r.failures) is flagged and r.ok is not flagged
        assert r.failures == ((msg,) if flagged else ())


def test_an_indefinite_orientation_p_has_no_certified_rate(policy):
    ori = policy.orientation
    neg = QuaternionDs._trusted(
        ori.mixture,
        np.asarray(ori.A),
        np.asarray(ori.attractor),
        np.asarray(ori.lmi_max_eigenvalues),
        -np.asarray(ori.P),
        ori.rate,
    )
    rep = certify(replace(policy, orientation=neg), n_samples=64)
    assert not rep.ok and np.isnan(rep.orientation_rate)
    assert any(f.startswith("orientation rate nan") for f in rep.failures)
