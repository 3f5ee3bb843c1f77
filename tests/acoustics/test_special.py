"""The numba ports of J1 and the Fresnel integrals against scipy.special.

Measured (scipy 1.17.1, numba 0.68.1, numpy 2.4.6, glibc, x86-64): every value below is
bit-identical to scipy, infinities and signed zeros included (max |diff| = 0, 0 ulp); NaNs come
at the same arguments (j1(+-inf), fresnel(nan), fresnel(|x| >= ~1.3e154), where x * x
overflows), only their sign/payload bits may differ. The
contract the kernels rely on is the looser one, within 2 ulp or 1e-16 absolute, which is what
would still hold with another libm's sin/cos; bit-identity is asserted only where it was
measured.
"""

import platform
import sys

import numba
import numpy as np
import pytest
import scipy
import scipy.special

from sonar_env.acoustics.special import fresnel, j1

# Bit-identity needs the same sin/cos/sqrt as scipy's build and the Cephes variants scipy
# 1.17 uses (fresnel through sinpi/cospi): measured on glibc x86-64 with scipy 1.17.
SAME_LIBM = (
    sys.platform == "linux"
    and platform.machine() in ("x86_64", "AMD64")
    and tuple(int(v) for v in scipy.__version__.split(".")[:2]) >= (1, 17)
)


@numba.njit
def _j1_array(x):
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = j1(x[i])
    return out


@numba.njit
def _fresnel_array(x):
    s = np.empty_like(x)
    c = np.empty_like(x)
    for i in range(x.size):
        s[i], c[i] = fresnel(x[i])
    return s, c


def _ulp_distance(a, b):
    """Units in the last place between float64 arrays (finite values, either sign)."""
    ia = a.view(np.int64)
    ib = b.view(np.int64)
    # Map the sign-magnitude bit patterns onto a monotone integer line (-0.0 and +0.0 -> 0).
    ia = np.where(ia < 0, np.int64(-(2**63)) - ia, ia)
    ib = np.where(ib < 0, np.int64(-(2**63)) - ib, ib)
    return np.abs(ia - ib)


def _assert_close(got, ref):
    np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
    finite = np.isfinite(ref)
    np.testing.assert_array_equal(got[~finite & ~np.isnan(ref)], ref[~finite & ~np.isnan(ref)])
    g, r = got[finite], ref[finite]
    ok = (_ulp_distance(g, r) <= 2) | (np.abs(g - r) <= 1e-16)
    assert ok.all(), f"{np.sum(~ok)} values off, e.g. {g[~ok][:3]} vs {r[~ok][:3]}"


def _assert_bit_identical(got, ref):
    # NaNs (same places: _assert_close) may differ in sign/payload bits.
    if SAME_LIBM:
        keep = ~np.isnan(ref)
        np.testing.assert_array_equal(got[keep].view(np.int64), ref[keep].view(np.int64))


def _ulps_around(x, n=3):
    """x and its n neighbours on either side."""
    out = [x]
    lo = hi = x
    for _ in range(n):
        lo, hi = np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf)
        out += [lo, hi]
    return out


J1_X = np.concatenate(
    [
        np.linspace(-60.0, 60.0, 200_001),  # both branches, |x| <= 5 and beyond
        -np.geomspace(1e-20, 1e20, 1_001),
        np.geomspace(1e-20, 1e20, 1_001),
        _ulps_around(5.0),  # the branch boundary
        _ulps_around(-5.0),
        [0.0, -0.0, 1e-300, -1e-300, 5e-324, np.finfo(float).tiny],
        [1e3, 1e8, -1e8, 1e15, 1e300, np.inf, -np.inf, np.nan],
    ]
)
# sqrt(2.5625) = 1.60078...; 1.6 itself (1.6**2 = 2.56) is well inside the rational branch.
FRESNEL_EDGE = float(np.sqrt(2.5625))
FRESNEL_X = np.concatenate(
    [
        np.linspace(-10.0, 10.0, 200_001),  # both branches, x^2 < 2.5625 and beyond
        -np.geomspace(1e-20, 1e20, 1_001),
        np.geomspace(1e-20, 1e20, 1_001),
        _ulps_around(FRESNEL_EDGE),  # the branch boundary, x^2 = 2.5625
        _ulps_around(-FRESNEL_EDGE),
        [1.6, -1.6],
        _ulps_around(36974.0),  # the large-argument limit branch
        [36973.0, 36975.0, -36973.0, -36975.0],
        np.linspace(36900.0, 37100.0, 2_001),
        [0.0, -0.0, 1e-300, 5e-324, 1e6, -1e6, 1e8, 1e154],
        [1e200, 1e300],  # x * x overflows: nan, in scipy too
        [np.inf, -np.inf, np.nan],
    ]
)


def test_j1_matches_scipy():
    got, ref = _j1_array(J1_X), scipy.special.j1(J1_X)
    _assert_close(got, ref)
    _assert_bit_identical(got, ref)


def test_fresnel_matches_scipy():
    s, c = _fresnel_array(FRESNEL_X)
    ref_s, ref_c = scipy.special.fresnel(FRESNEL_X)
    _assert_close(s, ref_s)
    _assert_close(c, ref_c)
    _assert_bit_identical(s, ref_s)
    _assert_bit_identical(c, ref_c)


def test_boundary_branches_are_exercised():
    # The grid straddles x^2 = 2.5625: FRESNEL_EDGE is the first double on the f, g side.
    assert FRESNEL_EDGE**2 >= 2.5625 > np.nextafter(FRESNEL_EDGE, 0.0) ** 2
    # Past 36974 only the leading asymptotic term is used; it still oscillates about 0.5.
    s, c = fresnel(36975.0)
    assert abs(s - 0.5) < 1e-5 and abs(c - 0.5) < 1e-5
    assert fresnel(np.inf) == (0.5, 0.5)
    assert fresnel(-np.inf) == (-0.5, -0.5)


def test_odd():
    x = np.concatenate([np.linspace(1e-3, 60.0, 10_001), [5.0, 1.6, 36974.5, 1e6, 1e-300]])
    np.testing.assert_array_equal(_j1_array(-x), -_j1_array(x))
    s, c = _fresnel_array(x)
    ms, mc = _fresnel_array(-x)
    np.testing.assert_array_equal(ms, -s)
    np.testing.assert_array_equal(mc, -c)
    # Signed zeros as in scipy: j1 keeps the sign, fresnel (like Cephes) gives +0.0.
    assert np.signbit(j1(-0.0)) and not np.signbit(j1(0.0))
    assert not any(np.signbit(fresnel(-0.0)))


def test_known_values():
    # J1 at its first zero and maximum; S(inf) = C(inf) = 1/2; C(1) and S(1) (DLMF 7.3).
    assert abs(j1(3.8317059702075123)) < 1e-15
    assert j1(1.8411837813406593) == pytest.approx(0.5818652242815964, abs=1e-15)
    s, c = fresnel(1.0)
    assert s == pytest.approx(0.4382591473903548, abs=1e-15)
    assert c == pytest.approx(0.7798934003768228, abs=1e-15)


def test_callable_from_python_and_njit():
    assert isinstance(j1(0.5), float)
    s, c = fresnel(0.5)
    assert isinstance(s, float) and isinstance(c, float)
    assert _j1_array(np.array([0.5]))[0] == j1(0.5)
    fs, fc = _fresnel_array(np.array([0.5]))
    assert (fs[0], fc[0]) == (s, c)
