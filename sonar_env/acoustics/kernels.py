"""Compiled loops of the simulator: leg geometry, cylinder echoes, synthesis and the ADC.

A capture of a few poles is a few hundred echo paths on arrays of 4 x 4 x K elements: in
numpy that is some hundred calls of a few microseconds each, dominated by call overhead.
These numba kernels do the same arithmetic in a handful of calls. They are the only
implementation of that arithmetic: :class:`~sonar_env.acoustics.simulator.EchoSimulator`
calls them for every scene (walls and second-order paths are added on top in numpy), so a
capture is the same whichever way it is asked for, one at a time or in a batch.

``cache=True`` stores the machine code beside this module: the first import on a machine
compiles (a few seconds), later ones load it.

The physics is documented in :mod:`sonar_env.acoustics.simulator` and
:mod:`sonar_env.acoustics.shadowing`; the comments here only say how it is computed.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sonar_env._jit import jit
from sonar_env.acoustics.special import fresnel, j1


@jit
def strip(v1: float, v2: float) -> float:  # pragma: no cover (compiled)
    """:func:`sonar_env.acoustics.shadowing.strip_transmission` of one strip."""
    s1, c1 = fresnel(v1)
    s2, c2 = fresnel(v2)
    dc = c2 - c1
    ds = s2 - s1
    re = 1.0 - 0.5 * (dc + ds)
    im = 0.5 * (dc - ds)
    return min(np.sqrt(re * re + im * im), 1.0)


@jit
def legs(
    cx: NDArray[np.float64],
    cy: NDArray[np.float64],
    radii: NDArray[np.float64],
    px: NDArray[np.float64],
    py: NDArray[np.float64],
    ka: float,
    wavelength: float,
) -> tuple[
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
]:  # pragma: no cover (compiled)
    """Transducer -> pole legs: range, direction, directivity and strip transmission.

    Args:
        cx: Pole centres along the bar's x (K,).
        cy: Pole centres along the bar's y (K,).
        radii: Pole radii (K,).
        px: Transducer positions along x (n,).
        py: Transducer positions along y (n,).
        ka: Wavenumber times aperture radius.
        wavelength: Acoustic wavelength, metres.

    Returns:
        ``dist, ux, uy, directivity, transmission``, each (n, K); the directivity is read
        toward the pole's centre (the legacy model's; :func:`specular_directivity` reads
        it at each path's specular point). The transmission is the
        product over the other poles of their Fresnel strips across the leg (to the
        reflection point, ``radius`` short of the centre); walls are not included.
    """
    n, k_ = px.size, cx.size
    dx = np.empty((n, k_))
    dy = np.empty((n, k_))
    dist = np.empty((n, k_))
    ux = np.empty((n, k_))
    uy = np.empty((n, k_))
    directivity = np.empty((n, k_))
    for t in range(n):
        for k in range(k_):
            dx[t, k] = cx[k] - px[t]
            dy[t, k] = cy[k] - py[t]
            d = np.hypot(dx[t, k], dy[t, k])
            # A pole centred on the transducer has no direction; it gets no echo below.
            inv = 1.0 / d if d > 0.0 else 0.0
            dist[t, k] = d
            ux[t, k] = dx[t, k] * inv
            uy[t, k] = dy[t, k] * inv
            # Baffled piston, sin(theta) = |uy| for the +x-facing face; a pole behind the
            # face, or one the transducer stands inside, gets 0.
            x = max(abs(uy[t, k]) * ka, 1e-8)
            front = ux[t, k] > 0.0 and d > radii[k]
            directivity[t, k] = j1(x) * 2.0 / x if front else 0.0
    transmission = np.ones((n, k_))
    two_over_lambda = 2.0 / wavelength
    for t in range(n):
        for k in range(k_):
            along = dist[t, k] - radii[k]
            product = 1.0
            for m in range(k_):
                if m == k:
                    continue
                d1 = ux[t, k] * dx[t, m] + uy[t, k] * dy[t, m]  # distance along the leg
                d2 = along - d1
                if d1 > 0.0 and d2 > 0.0:
                    h = ux[t, k] * dy[t, m] - uy[t, k] * dx[t, m]  # signed clearance
                    scale = np.sqrt((d1 + d2) / (d1 * d2) * two_over_lambda)
                    product *= strip((h - radii[m]) * scale, (h + radii[m]) * scale)
            transmission[t, k] = product
    return dist, ux, uy, directivity, transmission


@jit
def piston(ka: float, dx: float, dy: float) -> float:  # pragma: no cover (compiled)
    """Directivity of a +x-facing baffled piston toward the vector (dx, dy); 0 behind it."""
    d = np.hypot(dx, dy)
    if not (dx > 0.0 and d > 0.0):
        return 0.0
    x = max(abs(dy) / d * ka, 1e-8)
    return j1(x) * 2.0 / x


#: The reflection law is iterated until the surface normal moves less than this (radians):
#: a ka = 17 piston's directivity then moves by under 1e-8 of itself (the point moves by
#: ``a`` times it, the direction seen from the bar by ``a / r`` times that).
SPECULAR_TOLERANCE = 1e-8
#: Iterations allowed; those that converge take 3-15 (closer poles take more).
SPECULAR_ITERATIONS = 40
#: A step that turns the normal by more than this (about 60 deg) is a path with no stable
#: specular point, one that grazes a pole or passes behind it: the iteration stops.
SPECULAR_JUMP = 1.0


@jit
def _bisector(
    ax: float, ay: float, bx: float, by: float, qx: float, qy: float
) -> tuple[float, float, bool]:  # pragma: no cover (compiled)
    """Unit bisector of the directions from q to a and to b; ``False`` when they are opposite."""
    ux, uy = ax - qx, ay - qy
    vx, vy = bx - qx, by - qy
    du, dv = np.sqrt(ux * ux + uy * uy), np.sqrt(vx * vx + vy * vy)
    if du == 0.0 or dv == 0.0:
        return 0.0, 0.0, False
    mx = ux / du + vx / dv
    my = uy / du + vy / dv
    mm = np.sqrt(mx * mx + my * my)
    if mm < 1e-9:
        return 0.0, 0.0, False
    return mx / mm, my / mm, True


@jit
def specular_normal(
    tx: float, ty: float, rx: float, ry: float, cx: float, cy: float, a: float
) -> tuple[float, float]:  # pragma: no cover (compiled)
    """The outward normal at the specular point of the path t -> circle (c, a) -> r.

    The specular point ``c + a n`` is where the reflection law holds: ``n`` bisects the
    directions from that point to ``t`` and to ``r`` (the path length is stationary
    there). Fixed-point iteration from the bisector seen from the centre; each step
    shrinks the error by about ``a / (2 range)``. A path with no stable specular point
    (see ``SPECULAR_JUMP``) keeps the centre's bisector.
    """
    x0, y0, ok = _bisector(tx, ty, rx, ry, cx, cy)
    if not ok:
        return x0, y0
    nx, ny = x0, y0
    for _ in range(SPECULAR_ITERATIONS):
        mx, my, ok = _bisector(tx, ty, rx, ry, cx + a * nx, cy + a * ny)
        change = abs(mx - nx) + abs(my - ny)
        if not ok or change > SPECULAR_JUMP:
            break
        nx, ny = mx, my
        if change < SPECULAR_TOLERANCE:
            return nx, ny
    return x0, y0


@jit
def specular_directivity(
    cx: NDArray[np.float64],
    cy: NDArray[np.float64],
    radii: NDArray[np.float64],
    px: NDArray[np.float64],
    py: NDArray[np.float64],
    ka: float,
) -> NDArray[np.float64]:  # pragma: no cover (compiled)
    """Two-way directivity of each first-order path, read at its specular point.

    Args:
        cx: Pole centres along the bar's x (K,).
        cy: Pole centres along the bar's y (K,).
        radii: Pole radii (K,).
        px: Transducer positions along x (n,).
        py: Transducer positions along y (n,).
        ka: Wavenumber times aperture radius.

    Returns:
        ``D_tx(s) D_rx(s)``, shape (n, n, K), ``s`` the specular point of (tx, pole, rx);
        0 where a transducer is inside the pole or the point is behind its face.
    """
    n, k_ = px.size, cx.size
    out = np.empty((n, n, k_))
    for k in range(k_):
        for i in range(n):
            inside_i = np.hypot(cx[k] - px[i], cy[k] - py[i]) <= radii[k]
            for j in range(i, n):
                inside_j = np.hypot(cx[k] - px[j], cy[k] - py[j]) <= radii[k]
                g = 0.0
                if not (inside_i or inside_j):
                    nx, ny = specular_normal(px[i], py[i], px[j], py[j], cx[k], cy[k], radii[k])
                    sx, sy = cx[k] + radii[k] * nx, cy[k] + radii[k] * ny
                    g = piston(ka, sx - px[i], sy - py[i]) * piston(ka, sx - px[j], sy - py[j])
                # Reciprocity: (j, i) has the same specular point.
                out[i, j, k] = g
                out[j, i, k] = g
    return out


@jit
def second_order_directivity(
    cx: NDArray[np.float64],
    cy: NDArray[np.float64],
    radii: NDArray[np.float64],
    px: NDArray[np.float64],
    py: NDArray[np.float64],
    ka: float,
) -> NDArray[np.float64]:  # pragma: no cover (compiled)
    """Two-way directivity of each second-order path tx -> pole k -> pole l -> rx.

    The path's two specular points solve the reflection law at both poles at once (the
    path length is stationary in both): alternate :func:`specular_normal`-style steps at k
    (between tx and the point on l) and at l (between the point on k and rx), starting
    from the bisectors seen from the centres. The transmitter's directivity is read at the
    point on k, the receiver's at the point on l. A path with no stable pair of points (l
    behind k, grazing; see ``SPECULAR_JUMP``) keeps the centres' bisectors: such paths are
    near-forward bounces, the weakest of all (their ``a cos i`` is small).

    Returns:
        ``D_tx(s_k) D_rx(s_l)``, shape (n, n, K, K); 0 on the diagonal k == l and where a
        transducer is inside the pole it faces.
    """
    n, k_ = px.size, cx.size
    out = np.zeros((n, n, k_, k_))
    for k in range(k_):
        for m in range(k + 1, k_):
            for i in range(n):
                if np.hypot(cx[k] - px[i], cy[k] - py[i]) <= radii[k]:
                    continue
                for j in range(n):
                    if np.hypot(cx[m] - px[j], cy[m] - py[j]) <= radii[m]:
                        continue
                    # Start: k's normal between tx and l's centre, l's between k's and rx.
                    k0x, k0y, _ = _bisector(px[i], py[i], cx[m], cy[m], cx[k], cy[k])
                    l0x, l0y, _ = _bisector(cx[k], cy[k], px[j], py[j], cx[m], cy[m])
                    kx, ky, lx, ly = k0x, k0y, l0x, l0y
                    converged = False
                    for _ in range(SPECULAR_ITERATIONS):
                        sx, sy = cx[m] + radii[m] * lx, cy[m] + radii[m] * ly
                        nkx, nky, ok_k = _bisector(
                            px[i], py[i], sx, sy, cx[k] + radii[k] * kx, cy[k] + radii[k] * ky
                        )
                        sx, sy = cx[k] + radii[k] * nkx, cy[k] + radii[k] * nky
                        nlx, nly, ok_l = _bisector(
                            sx, sy, px[j], py[j], cx[m] + radii[m] * lx, cy[m] + radii[m] * ly
                        )
                        change = abs(nkx - kx) + abs(nky - ky) + abs(nlx - lx) + abs(nly - ly)
                        if not (ok_k and ok_l) or change > SPECULAR_JUMP:
                            break
                        kx, ky, lx, ly = nkx, nky, nlx, nly
                        if change < SPECULAR_TOLERANCE:
                            converged = True
                            break
                    if not converged:  # no stable pair of points: the centres' bisectors
                        kx, ky, lx, ly = k0x, k0y, l0x, l0y
                    skx, sky = cx[k] + radii[k] * kx, cy[k] + radii[k] * ky
                    slx, sly = cx[m] + radii[m] * lx, cy[m] + radii[m] * ly
                    g = piston(ka, skx - px[i], sky - py[i]) * piston(ka, slx - px[j], sly - py[j])
                    # Reciprocity: rx -> l -> k -> tx has the same two points.
                    out[i, j, k, m] = g
                    out[j, i, m, k] = g
    return out


@jit
def cylinder_paths(
    dist: NDArray[np.float64],
    ux: NDArray[np.float64],
    uy: NDArray[np.float64],
    gain: NDArray[np.float64],
    radii: NDArray[np.float64],
    channel_amp: NDArray[np.float64],
    attenuation: float,
    c: float,
    pair_gain: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:  # pragma: no cover (compiled)
    """First-order pole echoes: amplitude (counts) and delay (s) of each (tx, rx, pole).

    Args:
        dist: Leg ranges (n, K).
        ux: Leg directions, x (n, K).
        uy: Leg directions, y (n, K).
        gain: One-way leg gain (n, K): directivity times transmission in the centre model,
            the transmission alone in the specular one.
        radii: Pole radii (K,).
        channel_amp: Source counts times channel gain (n, n).
        attenuation: Amplitude absorption, 1/m.
        c: Speed of sound, m/s.
        pair_gain: The specular model's two-way directivity (n, n, K)
            (:func:`specular_directivity`), multiplied in; empty in the centre model.

    Returns:
        ``amp, delay``, each (n, n, K), channel ``tx * n + rx``.
    """
    n, k_ = dist.shape
    amp = np.empty((n, n, k_))
    delay = np.empty((n, n, k_))
    for i in range(n):
        for j in range(n):
            for k in range(k_):
                cos_bistatic = ux[i, k] * ux[j, k] + uy[i, k] * uy[j, k]
                a_cos = radii[k] * np.sqrt(max(0.5 + 0.5 * cos_bistatic, 0.0))
                r1 = max(dist[i, k] - a_cos, 1e-3)
                r2 = max(dist[j, k] - a_cos, 1e-3)
                rho = a_cos * r1 / (a_cos + 2.0 * r1)  # 1/rho = 1/r1 + 2/(a cos i)
                total = r1 + r2
                a = np.sqrt(rho / ((rho + r2) * r1 * total))
                a *= np.exp(-attenuation * total)
                a *= gain[i, k] * gain[j, k]
                if pair_gain.size:
                    a *= pair_gain[i, j, k]
                amp[i, j, k] = a * channel_amp[i, j]
                delay[i, j, k] = total / c
    return amp, delay


@jit
def synthesize(
    out: NDArray[np.float64],
    channel: NDArray[np.int64],
    amp: NDArray[np.float64],
    delay: NDArray[np.float64],
    table: NDArray[np.float64],
    rate: float,
    oversample: int,
) -> None:  # pragma: no cover (compiled)
    """Add the two-way pulse of every path into ``out``, in place.

    Each path's delay is rounded to the table's sub-sample grid; its pulse starts at the
    first whole sample at or after it. Silent paths and the part of a pulse past the record
    are skipped.

    Args:
        out: Channels of samples, (n_channels, n_samples), float64.
        channel: Each path's channel, ``tx * n_rx + rx``.
        amp: Each path's amplitude, ADC counts.
        delay: Each path's delay, seconds.
        table: The two-way pulse at each sub-sample phase, (oversample, taps).
        rate: The sample rate times ``oversample``, Hz.
        oversample: Sub-sample phases of ``table``.
    """
    n_samples, taps = out.shape[1], table.shape[1]
    for p in range(amp.size):
        a = amp[p]
        t = delay[p] * rate
        # Silent, late and non-finite paths write nothing (a NaN index would write anywhere:
        # numba does not check bounds).
        if a == 0.0 or not np.isfinite(a) or not 0.0 <= t < n_samples * oversample:
            continue
        m = np.int64(np.rint(t))
        n0 = -(-m // oversample)
        if n0 >= n_samples:
            continue
        row = table[n0 * oversample - m]
        ch = channel[p]
        for tap in range(min(taps, n_samples - n0)):
            out[ch, n0 + tap] += a * row[tap]


#: SplitMix64's increment (2^64 / golden ratio) and its output mix (Stafford's variant 13).
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


@jit
def noise_word(key: np.uint64, group: int) -> np.uint64:  # pragma: no cover (compiled)
    """The uniform draws of flat samples ``4 * group .. 4 * group + 3``: 16 bits each.

    Output ``group`` of SplitMix64 seeded with ``key``: a counter-based generator, so any
    output is one mix of ``key + (group + 1) * golden`` with no sequence to run through,
    and a capture's noise at a sample is the same whichever other samples are produced.
    """
    # All-uint64 arithmetic: numba turns uint64 mixed with a signed int into float64.
    z = key + (np.uint64(group) + np.uint64(1)) * _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


#: Salt of the second draw that refines an extreme bin of the normal table.
_TAIL_SALT = np.uint64(0xD1B54A32D192ED03)
#: Bins of each level of the normal table (the top 12 of a sample's 16 bits).
NORMAL_BINS = 4096


@jit
def _bin(word: np.uint64, k: int) -> int:  # pragma: no cover (compiled)
    """Sample ``k``'s bin (top 12 of its 16 bits) from its group's word."""
    return int((word >> np.uint64(16 * (k & 3) + 4)) & np.uint64(NORMAL_BINS - 1))


@jit
def unit_noise(
    normal: NDArray[np.float32], word: np.uint64, key: np.uint64, k: int
) -> np.float32:  # pragma: no cover
    """The N(0, 1) noise value (float32) of flat sample ``k`` in the stream keyed by ``key``.

    ``word`` is ``noise_word(key, k >> 2)`` (callers reuse it for the group's four
    samples). A two-level inverse-CDF lookup in ``normal`` (2, 4096): 12 of the sample's
    16 bits pick one of 4096 equal-probability bins; the two outermost bins (probability
    1/2048 in all) are split again into 4096 by a second, salted draw, so the tails run to
    5.4 sigma and both levels (32 KB) stay in L1 cache. Row 0 holds the bin centres'
    quantiles, row 1 those of the lowest bin's sub-bins; the highest bin is its mirror.
    """
    i = _bin(word, k)
    if 0 < i < NORMAL_BINS - 1:
        return normal[0, i]
    tail = normal[1, _bin(noise_word(key ^ _TAIL_SALT, k >> 2), k)]
    return tail if i == 0 else -tail


@jit
def unit_noise_array(
    normal: NDArray[np.float32], key: np.uint64, size: int
) -> NDArray[np.float32]:  # pragma: no cover
    """:func:`unit_noise` of flat samples ``0 .. size - 1``."""
    out = np.empty(size, np.float32)
    word = np.uint64(0)
    for k in range(size):
        if k & 3 == 0:
            word = noise_word(key, k >> 2)
        out[k] = unit_noise(normal, word, key, k)
    return out


@jit
def band_noise(
    size: int,
    n_samples: int,
    key: np.uint64,
    normal: NDArray[np.float32],
    band: NDArray[np.float64],
    warmup: int,
    top: int,
) -> NDArray[np.float32]:  # pragma: no cover (compiled)
    """Receive-band noise of a capture's first ``top`` samples of every channel, float32.

    Channel ``c`` is the recursion ``y[t] = a1 y[t-1] + a2 y[t-2] + b0 w[t] + b1 w[t-1]``
    run from rest at ``t = -warmup`` (:func:`~sonar_env.acoustics.pulse.
    receive_band_filter`), ``w(c, t)`` the unit white noise of the capture's stream at
    index ``c * (n_samples + warmup) + t + warmup``. A sample's value is the same
    arithmetic however far the channels are run, so a gated capture's noise (``top`` its
    latest sample in any channel, plus one) is the whole capture's, bit for bit.

    Args:
        size: Samples in the capture (channels times ``n_samples``).
        n_samples: Samples per channel.
        key: The capture's noise key.
        normal: The inverse-CDF noise table (see :func:`unit_noise`).
        band: ``(b0, b1, a1, a2)``, with ``b0, b1`` carrying the noise's rms.
        warmup: Samples the recursion runs before sample 0.
        top: Samples per channel to produce (at most ``n_samples``).

    Returns:
        The noise laid out as the capture (flat index ``c * n_samples + n``), set for
        ``n < top`` only.
    """
    n_ch = size // n_samples
    top = min(max(top, 0), n_samples)
    steps = top + warmup
    ext = n_samples + warmup
    # Time-major (steps, channels): the recursion's inner loop runs over the channels,
    # independent lanes that vectorise.
    white = np.empty((steps, n_ch), np.float32)
    for c in range(n_ch):
        group, word = -1, np.uint64(0)
        for t in range(steps):
            e = c * ext + t
            if e >> 2 != group:
                group = e >> 2
                word = noise_word(key, group)
            white[t, c] = unit_noise(normal, word, key, e)
    b0, b1, a1, a2 = band[0], band[1], band[2], band[3]
    y = np.empty((steps, n_ch), np.float32)
    y1 = np.zeros(n_ch)
    y2 = np.zeros(n_ch)
    w1 = np.zeros(n_ch)
    for t in range(steps):
        w = white[t]
        yt = y[t]
        for c in range(n_ch):
            x = np.float64(w[c])
            v = a1 * y1[c] + a2 * y2[c] + b0 * x + b1 * w1[c]
            y2[c] = y1[c]
            y1[c] = v
            w1[c] = x
            yt[c] = v
    # Into the capture's layout by rows (storing a step's 16 channels straight into it
    # puts them 4 KB apart, in one cache set).
    noise = np.empty(size, np.float32)
    for c in range(n_ch):
        row = noise[c * n_samples : c * n_samples + top]
        for t in range(top):
            row[t] = y[t + warmup, c]
    return noise


@jit
def digitize(
    out: NDArray[np.float64],
    echoes: NDArray[np.float64],
    samples: NDArray[np.int64],
    background: NDArray[np.float64],
    noisy: bool,
    key: np.uint64,
    normal: NDArray[np.float32],
    sigma: float,
    lo: float,
    hi: float,
    band: NDArray[np.float64],
    warmup: int,
    top: int,
    n_samples: int,
) -> int:  # pragma: no cover (compiled)
    """The rig and the ADC: ``out[i]`` is flat sample ``samples[i]`` of the capture.

    Background, noise, rounding to whole counts (half to even) and clipping to the ADC's
    range; the noise is float32, computed for the kept samples only: white,
    ``unit_noise(...) * sigma`` at flat sample ``k`` as
    :func:`~sonar_env.acoustics.simulator.gaussian_noise` makes it, or, when ``band`` is
    not empty, the receive-band noise of :func:`band_noise` (``band`` carries ``sigma``).

    Args:
        out: Output, (len(samples),); may be ``echoes`` itself when ``samples`` is every
            index (sample i is read before it is written).
        echoes: The noise-free echoes of the whole capture, flat.
        samples: Flat indices into the capture; one outside ``[0, echoes.size)`` gets NaN
            and is counted.
        background: The rig's crosstalk, flat, as ``echoes``.
        noisy: Whether to add noise.
        key: The capture's noise key (:func:`~sonar_env.acoustics.simulator.noise_key`).
        normal: The two-level inverse-CDF table (see :func:`unit_noise`).
        sigma: Noise standard deviation, ADC counts.
        lo: Lowest ADC count.
        hi: Highest ADC count.
        band: Receive-band recursion ``(b0, b1, a1, a2)``, b's times sigma; empty: white.
        warmup: The band recursion's samples before a channel's first.
        top: The latest within-channel index of ``samples``, plus one (band noise only).
        n_samples: Samples per channel (where the band noise's channels start).

    Returns:
        How many of ``samples`` lie outside the capture (0 when all is well).
    """
    s32 = np.float32(sigma)
    outside = 0
    group, word = -1, np.uint64(0)
    shaped_noise = noisy and band.size > 0
    shaped = np.empty(0, np.float32)
    if shaped_noise:
        shaped = band_noise(echoes.size, n_samples, key, normal, band, warmup, top)
    for i in range(samples.size):
        k = samples[i]
        if not 0 <= k < echoes.size:
            outside += 1
            out[i] = np.nan
            continue
        v = echoes[k] + background[k]
        if shaped_noise:
            v += np.float64(shaped[k])
        elif noisy:
            if k >> 2 != group:  # gated samples come in runs: one word per four of them
                group = k >> 2
                word = noise_word(key, group)
            v += np.float64(unit_noise(normal, word, key, k) * s32)
        out[i] = min(max(np.rint(v), lo), hi)
    return outside


#: The rig and the air as :func:`first_order_capture` takes them: transducer x and y
#: (n,), ka, wavelength, channel amplitudes (n, n), attenuation, speed of sound, the pulse
#: table, the oversampled rate and the oversampling.
RigConstants = tuple[
    NDArray[np.float64],
    NDArray[np.float64],
    float,
    float,
    NDArray[np.float64],
    float,
    float,
    NDArray[np.float64],
    float,
    int,
]


@jit
def first_order_capture(
    out: NDArray[np.float64],
    cx: NDArray[np.float64],
    cy: NDArray[np.float64],
    radii: NDArray[np.float64],
    rig: RigConstants,
    specular: bool,
) -> None:  # pragma: no cover (compiled)
    """The pole echoes of a wall-free scene added into ``out`` (n * n, n_samples): one call.

    Args:
        out: Channels of samples, added to.
        cx: Pole centres along the bar's x.
        cy: Pole centres along the bar's y.
        radii: Pole radii.
        rig: The rig and the air (see ``RigConstants``).
        specular: Read directivity at each path's specular point (else toward the centre).
    """
    if cx.size == 0:
        return
    px, py, ka, wavelength, channel_amp, attenuation, c, table, rate, oversample = rig
    dist, ux, uy, directivity, transmission = legs(cx, cy, radii, px, py, ka, wavelength)
    if specular:
        pair = specular_directivity(cx, cy, radii, px, py, ka)
        amp, delay = cylinder_paths(
            dist, ux, uy, transmission, radii, channel_amp, attenuation, c, pair
        )
    else:
        amp, delay = cylinder_paths(
            dist,
            ux,
            uy,
            directivity * transmission,
            radii,
            channel_amp,
            attenuation,
            c,
            np.empty((0, 0, 0)),
        )
    k_ = cx.size
    channel = np.repeat(np.arange(out.shape[0]), k_)
    synthesize(out, channel, amp.ravel(), delay.ravel(), table, rate, oversample)


@jit
def shadowed_poles(
    cx: NDArray[np.float64],
    cy: NDArray[np.float64],
    radii: NDArray[np.float64],
    px: NDArray[np.float64],
    py: NDArray[np.float64],
    ka: float,
    wavelength: float,
    threshold: float,
) -> NDArray[np.bool_]:  # pragma: no cover (compiled)
    """Per pole of a wall-free scene, whether most of its (tx, rx) paths are shadowed.

    :meth:`~sonar_env.acoustics.simulator.EchoSimulator.occlusion`'s ``shadowed``, in one
    call: a path is shadowed when its two-way transmission is below ``threshold``
    (amplitude), and a pole when more than half of its paths are.
    """
    transmission = legs(cx, cy, radii, px, py, ka, wavelength)[4]
    n, k_ = transmission.shape
    out = np.zeros(k_, np.bool_)
    for k in range(k_):
        count = 0
        for i in range(n):
            for j in range(n):
                if transmission[i, k] * transmission[j, k] < threshold:
                    count += 1
        out[k] = count / (n * n) > 0.5
    return out


@jit
def first_order_batch(
    out: NDArray[np.float64],
    samples: NDArray[np.int64],
    offsets: NDArray[np.int64],
    wx: NDArray[np.float64],
    wy: NDArray[np.float64],
    radii: NDArray[np.float64],
    pose: NDArray[np.float64],
    rig: RigConstants,
    background: NDArray[np.float64],
    noisy: NDArray[np.bool_],
    keys: NDArray[np.uint64],
    normal: NDArray[np.float32],
    sigma: float,
    lo: float,
    hi: float,
    n_samples: int,
    specular: bool,
    band: NDArray[np.float64],
    warmup: int,
    top: int,
) -> int:  # pragma: no cover (compiled)
    """B wall-free captures, each :func:`first_order_capture` then :func:`digitize`: one call.

    Args:
        out: Output (B, len(samples)).
        samples: Flat indices into a capture to keep.
        offsets: Capture b's poles are ``offsets[b]:offsets[b + 1]`` of ``wx``, ``wy``,
            ``radii`` (world coordinates).
        wx: Pole centres, world x, all captures concatenated.
        wy: Pole centres, world y.
        radii: Pole radii.
        pose: Per capture (x, y, cos heading, sin heading) of the bar.
        rig: The rig and the air (see ``RigConstants``).
        background: The rig's crosstalk, flat.
        noisy: Per capture, whether it has noise.
        keys: Per capture, its noise key (read where ``noisy``).
        normal: The inverse-CDF noise table.
        sigma: Noise standard deviation, ADC counts.
        lo: Lowest ADC count.
        hi: Highest ADC count.
        n_samples: Samples per channel.
        specular: Directivity at the specular point (see :func:`first_order_capture`).
        band: Receive-band recursion, b's times sigma; empty: white (see :func:`digitize`).
        warmup: The band recursion's samples before a channel's first.
        top: The latest within-channel index of ``samples``, plus one.

    Returns:
        How many of ``samples`` lie outside a capture (0 when all is well).
    """
    n = rig[0].size
    echoes = np.empty((n * n, n_samples))
    flat = echoes.reshape(-1)
    outside = 0
    for b in range(out.shape[0]):
        echoes[:] = 0.0
        k0, k1 = offsets[b], offsets[b + 1]
        x, y, cb, sb = pose[b, 0], pose[b, 1], pose[b, 2], pose[b, 3]
        # EchoSimulator._to_bar, the same operations.
        dx = wx[k0:k1] - x
        dy = wy[k0:k1] - y
        first_order_capture(
            echoes, dx * cb + dy * sb, dy * cb - dx * sb, radii[k0:k1], rig, specular
        )
        outside += digitize(
            out[b],
            flat,
            samples,
            background,
            noisy[b],
            keys[b],
            normal,
            sigma,
            lo,
            hi,
            band,
            warmup,
            top,
            n_samples,
        )
    return outside


@jit
def first_order_mixed(
    out: NDArray[np.float64],
    samples: NDArray[np.int64],
    offsets: NDArray[np.int64],
    wx: NDArray[np.float64],
    wy: NDArray[np.float64],
    radii: NDArray[np.float64],
    pose: NDArray[np.float64],
    model: NDArray[np.int64],
    px: NDArray[np.float64],
    py: NDArray[np.float64],
    ka: NDArray[np.float64],
    wavelength: NDArray[np.float64],
    channel_amp: NDArray[np.float64],
    attenuation: NDArray[np.float64],
    c: NDArray[np.float64],
    table: NDArray[np.float64],
    rate: float,
    oversample: int,
    background: NDArray[np.float64],
    background_row: NDArray[np.int64],
    noisy: NDArray[np.bool_],
    keys: NDArray[np.uint64],
    normal: NDArray[np.float32],
    sigma: NDArray[np.float64],
    lo: float,
    hi: float,
    n_samples: int,
    specular: bool,
    band: NDArray[np.float64],
    warmup: int,
    top: int,
) -> int:  # pragma: no cover (compiled)
    """:func:`first_order_batch` of captures each with its own air and gains: one call.

    Capture ``b`` is simulated with rig model ``g = model[b]``: row ``g`` of ``ka``,
    ``wavelength``, ``channel_amp``, ``attenuation``, ``c``, ``sigma`` and ``band``, and
    row ``background_row[g]`` of ``background``; the rest (positions, pulse table, rate,
    ADC) shared. Each capture's operations are those of :func:`first_order_batch` with
    that model's constants, so a capture is the same bit for bit (a domain-randomised
    batch: one simulator a sub-env).

    Returns:
        How many of ``samples`` lie outside a capture, summed over the captures.
    """
    n = px.size
    echoes = np.empty((n * n, n_samples))
    flat = echoes.reshape(-1)
    outside = 0
    for b in range(out.shape[0]):
        echoes[:] = 0.0
        g = model[b]
        k0, k1 = offsets[b], offsets[b + 1]
        x, y, cb, sb = pose[b, 0], pose[b, 1], pose[b, 2], pose[b, 3]
        dx = wx[k0:k1] - x
        dy = wy[k0:k1] - y
        rig = (
            px,
            py,
            ka[g],
            wavelength[g],
            channel_amp[g],
            attenuation[g],
            c[g],
            table,
            rate,
            oversample,
        )
        first_order_capture(
            echoes, dx * cb + dy * sb, dy * cb - dx * sb, radii[k0:k1], rig, specular
        )
        outside += digitize(
            out[b],
            flat,
            samples,
            background[background_row[g]],
            noisy[b],
            keys[b],
            normal,
            sigma[g],
            lo,
            hi,
            band[g],
            warmup,
            top,
            n_samples,
        )
    return outside
