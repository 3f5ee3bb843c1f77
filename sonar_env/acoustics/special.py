"""Special functions for numba kernels: the Bessel function J1 and the Fresnel integrals.

The jitted acoustics kernels run in numba's ``nopython`` mode, where ``scipy.special`` cannot
be called, yet they need ``J1`` (piston directivity ``2 J1(ka sin t) / (ka sin t)``) and the
Fresnel integrals (strip diffraction, :mod:`sonar_env.acoustics.shadowing`). These are scalar
numba ports of the routines scipy itself evaluates, from the Cephes Math Library by Stephen
L. Moshier (``j1.c``, release 2.8; ``fresnl.c``, release 2.1; ``polevl.c``):

* :func:`j1` is Cephes ``j1`` as it stands in scipy 1.17 (the original: no small-argument
  shortcut, and the phase ``x - 3 pi / 4`` rounded before ``cos`` / ``sin`` at all ``x > 5``).
* :func:`fresnel` is Cephes ``fresnl`` with scipy's changes (``xsf/cephes/fresnl.h``): ``+-inf``
  gives ``+-0.5``, and ``sin(pi x^2 / 2)``, ``cos(pi x^2 / 2)`` are taken as ``sinpi`` /
  ``cospi`` of ``x^2 / 2`` (argument reduced exactly, mod 2; ``xsf/cephes/trig.h``).

The coefficients are copied verbatim from the Cephes sources and the operations are done in
the same order, without ``fastmath``, so that the results are bit-identical to
``scipy.special.j1`` and ``scipy.special.fresnel`` (scipy 1.17.1, x86-64; checked by
``tests/acoustics/test_special.py``).

Why not call scipy's own exports? ``scipy.special.cython_special`` exports ``j1`` and
``fresnel`` (``__pyx_fuse_1fresnel``) as C functions that numba can call through
``numba.extending.get_cython_function_address`` and ctypes. Measured against this module
(issue 15; scipy 1.17.1, numba 0.68.1, 10^6 random arguments per range, 2-core VM):

* accuracy: the same, bit for bit, on J1 over [0, 17.4] (the kernels' ka sin theta) and
  [-1000, 1000], and on both Fresnel integrals over [-8, 8] and [-100, 100];
* speed: J1 70 ns a call either way; Fresnel over [-8, 8] 99 ns here against 160 ns
  through ctypes (its two results come back through pointers); one leg of the kernels
  (directivity and a strip's two Fresnel pairs) 206-273 ns here against 218-402 ns;
* caching, which decides it: numba refuses ``cache=True`` for a function that calls a
  ctypes pointer ("uses dynamic globals"), so every kernel calling J1 or the Fresnel
  integrals would be compiled again in every process, the env's subprocess workers
  included: 59 s to import and take a first capture with an empty cache (on the loaded
  VM), against 3.4 s from the cache.

So the port stays: the same numbers, no slower, and cacheable.
"""

from __future__ import annotations

import math

import numpy as np

from sonar_env._jit import jit

# --- polevl.c --------------------------------------------------------------------------------


@jit
def _polevl(x: float, coef: np.ndarray, n: int) -> float:
    """Evaluate ``coef[0] x^n + coef[1] x^(n-1) + ... + coef[n]`` (Horner, Cephes order).

    Args:
        x: Argument.
        coef: The ``n + 1`` coefficients, highest power first.
        n: Degree of the polynomial.

    Returns:
        The polynomial's value at ``x``.
    """
    ans = coef[0]
    for i in range(1, n + 1):
        ans = ans * x + coef[i]
    return ans


@jit
def _p1evl(x: float, coef: np.ndarray, n: int) -> float:
    """Evaluate the monic polynomial ``x^n + coef[0] x^(n-1) + ... + coef[n-1]``.

    Args:
        x: Argument.
        coef: The ``n`` coefficients below the leading (unit) one, highest power first.
        n: Degree of the polynomial.

    Returns:
        The polynomial's value at ``x``.
    """
    ans = x + coef[0]
    for i in range(1, n):
        ans = ans * x + coef[i]
    return ans


# --- trig.h (scipy, Josh Wilson 2020) --------------------------------------------------------


@jit
def _sinpi(x: float) -> float:
    """``sin(pi x)`` with the argument reduced exactly (mod 2) before the multiplication by pi.

    Args:
        x: Argument, in half-turns.

    Returns:
        ``sin(pi x)``.
    """
    s = 1.0
    if math.copysign(1.0, x) < 0.0:  # signbit
        x = -x
        s = -1.0
    r = np.fmod(x, 2.0)
    if r < 0.5:
        return s * math.sin(math.pi * r)
    if r > 1.5:
        return s * math.sin(math.pi * (r - 2.0))
    return -s * math.sin(math.pi * (r - 1.0))


@jit
def _cospi(x: float) -> float:
    """``cos(pi x)`` with the argument reduced exactly (mod 2) before the multiplication by pi.

    Args:
        x: Argument, in half-turns.

    Returns:
        ``cos(pi x)`` (``+0.0``, never ``-0.0``, at the zeros).
    """
    if x < 0.0:
        x = -x
    r = np.fmod(x, 2.0)
    if r == 0.5:
        return 0.0
    if r < 1.0:
        return -math.sin(math.pi * (r - 0.5))
    return math.sin(math.pi * (r - 1.5))


# --- j1.c ------------------------------------------------------------------------------------

_J1_RP = np.array(
    [
        -8.99971225705559398224e8,
        4.52228297998194034323e11,
        -7.27494245221818276015e13,
        3.68295732863852883286e15,
    ],
    dtype=np.float64,
)
_J1_RQ = np.array(  # leading 1.0 omitted (p1evl)
    [
        6.20836478118054335476e2,
        2.56987256757748830383e5,
        8.35146791431949253037e7,
        2.21511595479792499675e10,
        4.74914122079991414898e12,
        7.84369607876235854894e14,
        8.95222336184627338078e16,
        5.32278620332680085395e18,
    ],
    dtype=np.float64,
)
_J1_PP = np.array(
    [
        7.62125616208173112003e-4,
        7.31397056940917570436e-2,
        1.12719608129684925192e0,
        5.11207951146807644818e0,
        8.42404590141772420927e0,
        5.21451598682361504063e0,
        1.00000000000000000254e0,
    ],
    dtype=np.float64,
)
_J1_PQ = np.array(
    [
        5.71323128072548699714e-4,
        6.88455908754495404082e-2,
        1.10514232634061696926e0,
        5.07386386128601488557e0,
        8.39985554327604159757e0,
        5.20982848682361821619e0,
        9.99999999999999997461e-1,
    ],
    dtype=np.float64,
)
_J1_QP = np.array(
    [
        5.10862594750176621635e-2,
        4.98213872951233449420e0,
        7.58238284132545283818e1,
        3.66779609360150777800e2,
        7.10856304998926107277e2,
        5.97489612400613639965e2,
        2.11688757100572135698e2,
        2.52070205858023719784e1,
    ],
    dtype=np.float64,
)
_J1_QQ = np.array(  # leading 1.0 omitted (p1evl)
    [
        7.42373277035675149943e1,
        1.05644886038262816351e3,
        4.98641058337653607651e3,
        9.56231892404756170795e3,
        7.99704160447350683650e3,
        2.82619278517639096600e3,
        3.36093607810698293419e2,
    ],
    dtype=np.float64,
)
_J1_Z1 = 1.46819706421238932572e1  # square of the first zero of J1
_J1_Z2 = 4.92184563216946036703e1  # square of the second zero of J1
_THPIO4 = 2.356194490192344928846982537459627163148  # 3 pi / 4
_SQRT2OPI = 7.978845608028653558798921198687637369517e-1  # sqrt(2 / pi)


@jit
def j1(x: float) -> float:
    """Bessel function of the first kind of order one, ``J1(x)`` (Cephes ``j1``).

    A rational approximation with the first two zeros factored out for ``|x| <= 5``, the
    Hankel asymptotic form ``sqrt(2 / (pi x)) (P cos(x - 3 pi / 4) - (5 / x) Q sin(...))``
    with rational ``P``, ``Q`` in ``(5 / x)^2`` beyond. Odd in ``x``. Bit-identical to
    ``scipy.special.j1``, ``nan`` at ``+-inf`` included. Absolute error ~2.6e-16 on [0, 30];
    it grows with ``x`` from the rounding of ``x - 3 pi / 4`` (~2e-13 at ``x = 1e8``).

    Args:
        x: Argument.

    Returns:
        ``J1(x)``.
    """
    if x < 0.0:
        return -_j1_nonneg(-x)
    return _j1_nonneg(x)


@jit
def _j1_nonneg(x: float) -> float:
    """``J1(x)`` for ``x >= 0`` (or nan); the body of :func:`j1`.

    Args:
        x: Non-negative argument.

    Returns:
        ``J1(x)``.
    """
    if x <= 5.0:
        z = x * x
        w = _polevl(z, _J1_RP, 3) / _p1evl(z, _J1_RQ, 8)
        return w * x * (z - _J1_Z1) * (z - _J1_Z2)

    w = 5.0 / x
    z = w * w
    p = _polevl(z, _J1_PP, 6) / _polevl(z, _J1_PQ, 6)
    q = _polevl(z, _J1_QP, 7) / _p1evl(z, _J1_QQ, 7)
    xn = x - _THPIO4
    p = p * math.cos(xn) - w * q * math.sin(xn)
    return p * _SQRT2OPI / math.sqrt(x)


# --- fresnl.c --------------------------------------------------------------------------------

# S(x) for small x
_FRESNL_SN = np.array(
    [
        -2.99181919401019853726e3,
        7.08840045257738576863e5,
        -6.29741486205862506537e7,
        2.54890880573376359104e9,
        -4.42979518059697779103e10,
        3.18016297876567817986e11,
    ],
    dtype=np.float64,
)
_FRESNL_SD = np.array(  # leading 1.0 omitted (p1evl)
    [
        2.81376268889994315696e2,
        4.55847810806532581675e4,
        5.17343888770096400730e6,
        4.19320245898111231129e8,
        2.24411795645340920940e10,
        6.07366389490084639049e11,
    ],
    dtype=np.float64,
)
# C(x) for small x
_FRESNL_CN = np.array(
    [
        -4.98843114573573548651e-8,
        9.50428062829859605134e-6,
        -6.45191435683965050962e-4,
        1.88843319396703850064e-2,
        -2.05525900955013891793e-1,
        9.99999999999999998822e-1,
    ],
    dtype=np.float64,
)
_FRESNL_CD = np.array(
    [
        3.99982968972495980367e-12,
        9.15439215774657478799e-10,
        1.25001862479598821474e-7,
        1.22262789024179030997e-5,
        8.68029542941784300606e-4,
        4.12142090722199792936e-2,
        1.00000000000000000118e0,
    ],
    dtype=np.float64,
)
# Auxiliary function f(x)
_FRESNL_FN = np.array(
    [
        4.21543555043677546506e-1,
        1.43407919780758885261e-1,
        1.15220955073585758835e-2,
        3.45017939782574027900e-4,
        4.63613749287867322088e-6,
        3.05568983790257605827e-8,
        1.02304514164907233465e-10,
        1.72010743268161828879e-13,
        1.34283276233062758925e-16,
        3.76329711269987889006e-20,
    ],
    dtype=np.float64,
)
_FRESNL_FD = np.array(  # leading 1.0 omitted (p1evl)
    [
        7.51586398353378947175e-1,
        1.16888925859191382142e-1,
        6.44051526508858611005e-3,
        1.55934409164153020873e-4,
        1.84627567348930545870e-6,
        1.12699224763999035261e-8,
        3.60140029589371370404e-11,
        5.88754533621578410010e-14,
        4.52001434074129701496e-17,
        1.25443237090011264384e-20,
    ],
    dtype=np.float64,
)
# Auxiliary function g(x)
_FRESNL_GN = np.array(
    [
        5.04442073643383265887e-1,
        1.97102833525523411709e-1,
        1.87648584092575249293e-2,
        6.84079380915393090172e-4,
        1.15138826111884280931e-5,
        9.82852443688422223854e-8,
        4.45344415861750144738e-10,
        1.08268041139020870318e-12,
        1.37555460633261799868e-15,
        8.36354435630677421531e-19,
        1.86958710162783235106e-22,
    ],
    dtype=np.float64,
)
_FRESNL_GD = np.array(  # leading 1.0 omitted (p1evl)
    [
        1.47495759925128324529e0,
        3.37748989120019970451e-1,
        2.53603741420338795122e-2,
        8.14679107184306179049e-4,
        1.27545075667729118702e-5,
        1.04314589657571990585e-7,
        4.60680728146520428211e-10,
        1.10273215066240270757e-12,
        1.38796531259578871258e-15,
        8.39158816283118707363e-19,
        1.86958710162783236342e-22,
    ],
    dtype=np.float64,
)


@jit
def fresnel(x: float) -> tuple[float, float]:
    """Fresnel integrals ``S(x)`` and ``C(x)`` (Cephes ``fresnl``), in scipy's order.

    ``S(x) = int_0^x sin(pi t^2 / 2) dt`` and ``C(x) = int_0^x cos(pi t^2 / 2) dt``. Rational
    approximations for ``x^2 < 2.5625``; for larger ``x`` the auxiliary functions ``f``, ``g``
    with ``C = 0.5 + (f sin(pi x^2 / 2) - g cos(pi x^2 / 2)) / (pi x)`` and
    ``S = 0.5 - (f cos(...) + g sin(...)) / (pi x)``; for ``x > 36974`` only the leading
    ``f = 1``, ``g = 0`` terms. Odd in ``x`` (but ``-0.0`` gives ``+0.0``, as in scipy).
    Bit-identical to ``scipy.special.fresnel``; relative error ~2e-15 on [0, 10]. Like scipy,
    ``nan`` for ``|x| >~ 1.3e154``, where ``x * x`` overflows.

    Args:
        x: Argument.

    Returns:
        ``(S(x), C(x))``, the order of ``scipy.special.fresnel``.
    """
    if math.isinf(x):
        cc = 0.5
        ss = 0.5
    else:
        ax = abs(x)
        x2 = ax * ax
        if x2 < 2.5625:
            t = x2 * x2
            ss = ax * x2 * _polevl(t, _FRESNL_SN, 5) / _p1evl(t, _FRESNL_SD, 6)
            cc = ax * _polevl(t, _FRESNL_CN, 5) / _polevl(t, _FRESNL_CD, 6)
        elif ax > 36974.0:
            # http://functions.wolfram.com/GammaBetaErf/FresnelC/06/02/ (and FresnelS)
            cc = 0.5 + 1.0 / (math.pi * ax) * _sinpi(ax * ax / 2.0)
            ss = 0.5 - 1.0 / (math.pi * ax) * _cospi(ax * ax / 2.0)
        else:
            # Asymptotic power series auxiliary functions for large argument.
            t = math.pi * x2
            u = 1.0 / (t * t)
            t = 1.0 / t
            f = 1.0 - u * _polevl(u, _FRESNL_FN, 9) / _p1evl(u, _FRESNL_FD, 10)
            g = t * _polevl(u, _FRESNL_GN, 10) / _p1evl(u, _FRESNL_GD, 11)
            c = _cospi(x2 / 2.0)
            s = _sinpi(x2 / 2.0)
            t = math.pi * ax
            cc = 0.5 + (f * s - g * c) / t
            ss = 0.5 - (f * c + g * s) / t
    if x < 0.0:
        cc = -cc
        ss = -ss
    return ss, cc
