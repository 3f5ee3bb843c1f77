"""The acoustic simulator: full-matrix echoes of poles and walls seen by a sonar bar.

Every echo path (transmitter, receiver, reflector) is an amplitude and a delay; the capture
is the sum of the precomputed two-way pulse placed at each delay (gathered from a 32-times
oversampled table), plus the rig's deterministic crosstalk, analogue noise and the ADC's
rounding and clipping. The geometry is vectorised over (tx, rx, reflector): no Python loop
runs per path.

Physics (BRIEF section 5): time of flight at the speed of sound of :class:`Medium`;
spherical spreading; ISO 9613-1 absorption over the path; baffled-piston directivity on
transmit and on receive; a rigid cylinder's geometric-optics echo; image-source walls;
optional second-order pole-to-pole reflections; soft Fresnel shadows
(:mod:`sonar_env.acoustics.shadowing`).

The cylinder echo is astigmatic geometric optics (Pierce, Acoustics, section 8.6): a
spherical wave from range r1 reflects off a convex surface of radius a, which in the
horizontal plane makes a reflected wavefront of radius rho, 1/rho = 1/r1 + 2/(a cos i), i
the angle of incidence (half the bistatic angle); vertically the pole is a plane mirror.
At the receiver, r2 further on,

    p = p0 / sqrt(r1 (r1 + r2)) * sqrt(rho / (rho + r2)),

which for a monostatic path (r1 = r2 = r, i = 0) is exactly the BRIEF's
p0 (1/(2r)) sqrt(a/(r+a)). Ranges are to the specular point (the centre minus a cos i).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.special import j1, ndtri

from sonar_env.acoustics.directivity import piston_directivity
from sonar_env.acoustics.medium import Medium
from sonar_env.acoustics.pulse import OVERSAMPLE, pulse_table
from sonar_env.acoustics.rig import Rig
from sonar_env.acoustics.shadowing import leg_transmission, segments_cross, strip_transmission
from sonar_env.geometry import Pose
from sonar_env.scene import Scene

#: A path is labelled shadowed when its two-way amplitude is below -10 dB (0.32) of the
#: unshadowed echo: a pole 2.5-5 cm in front on the same axis takes it to -8..-13 dB per leg.
SHADOW_THRESHOLD_DB = -10.0
#: Where :meth:`EchoSimulator.acquire_batch` parks padding cylinders (bar frame, metres).
_DUMMY_CENTER = (-10.0, 0.0)


@dataclass(frozen=True)
class Occlusion:
    """How much each echo path of each pole is shadowed by the other poles (and walls).

    Attributes:
        path_gain: Two-way amplitude transmission, shape (n_tx, n_rx, n_cylinders), in
            [0, 1]: the product of the transmit leg's and the receive leg's transmission.
        shadowed_paths: ``path_gain`` below ``threshold_db``, same shape.
        shadowed: Per cylinder, True when most of its paths (more than half) are shadowed;
            the same transmission is applied inside the simulated echoes.
        threshold_db: The path threshold used, dB of amplitude.
    """

    path_gain: NDArray[np.float64]
    shadowed_paths: NDArray[np.bool_]
    shadowed: NDArray[np.bool_]
    threshold_db: float = SHADOW_THRESHOLD_DB


class EchoSimulator:
    """A reusable, fast full-matrix echo simulator for one rig in one medium.

    Args:
        rig: The sensor bar.
        medium: The air.
        walls: Include first-order wall echoes (image sources, p0 / (r1 + r2)).
        second_order: Include pole -> pole -> receiver reflections.
        oversample: Sub-sample phases of the pulse table.
    """

    def __init__(
        self,
        rig: Rig | None = None,
        medium: Medium | None = None,
        walls: bool = True,
        second_order: bool = False,
        oversample: int = OVERSAMPLE,
    ) -> None:
        if int(oversample) != oversample or oversample < 1:
            raise ValueError(f"oversample must be a positive integer, got {oversample}")
        self.rig = rig if rig is not None else Rig.paper()
        self.medium = medium if medium is not None else Medium()
        self.walls = bool(walls)
        self.second_order = bool(second_order)
        self.oversample = int(oversample)
        r = self.rig
        self.c = self.medium.speed_of_sound
        self.wavelength = self.c / r.center_frequency_hz
        # ISO 9613-1 gives dB/m on the pressure level: amplitude factor exp(-att * r).
        self.attenuation = (
            self.medium.absorption_db_per_m(r.center_frequency_hz) * math.log(10) / 20
        )
        self.ka = 2.0 * math.pi / self.wavelength * r.aperture_radius
        self.table = pulse_table(r, self.oversample)
        self.taps = self.table.shape[1]
        self.n = r.n_transducers
        self.positions = r.position_array
        self._px = self.positions[:, 0, None].copy()
        self._py = self.positions[:, 1, None].copy()
        self.channel_amp = r.source_counts * r.channel_gains
        self.stride = r.n_samples + self.taps
        self._tap_index = np.arange(self.taps)
        self._eye = np.eye(self.n, dtype=bool)
        self.background = self._crosstalk()
        self._channel_cache: dict[int, NDArray[np.int64]] = {}
        self._last_scene: tuple[Scene, NDArray[np.float64], NDArray[np.float64]] | None = None
        self._window_cache: (
            tuple[bytes, tuple[NDArray[np.int64], int, NDArray[np.int64]]] | None
        ) = None
        self._batch_scenes: dict[int, tuple[Scene, NDArray[np.float64], NDArray[np.float64]]] = {}
        self._lo = -float(r.full_scale)
        self._hi = float(r.full_scale - 1)

    # ----------------------------------------------------------------- public
    def acquire(
        self, scene: Scene, pose: Pose, rng: np.random.Generator | None = None
    ) -> NDArray[np.float64]:
        """One full-matrix capture in ADC counts, shape (n_tx, n_rx, n_samples).

        Args:
            scene: Obstacles in world coordinates.
            pose: The bar's pose in the world.
            rng: Source of the analogue noise. ``None`` gives a noise-free, deterministic
                capture (still quantised); every random number comes from ``rng``.

        Returns:
            Signed, quantised ADC counts as float64.
        """
        ch, amp, delay = self.paths(scene, pose)
        x = self._synthesize(ch, amp, delay, self.background)
        if rng is not None and self.rig.noise_lsb > 0:
            x += gaussian_noise(rng, x.shape, self.rig.noise_lsb)
        np.rint(x, out=x)
        np.clip(x, self._lo, self._hi, out=x)
        return x

    def acquire_batch(
        self,
        scenes: Sequence[Scene],
        poses: Sequence[Pose],
        rngs: Sequence[np.random.Generator | None],
        samples: NDArray[np.int64] | None = None,
    ) -> NDArray[np.float64]:
        """Captures of B scenes at once; capture b equals ``acquire(scenes[b], poses[b], rngs[b])``.

        The cylinder geometry of all scenes is one padded computation (zero-amplitude
        dummies behind the bar fill scenes to the largest obstacle count) and the synthesis
        is one ``bincount``. Each capture's noise comes from its own generator, drawn exactly
        as :meth:`acquire` draws it, so the generators end in the same state.

        Args:
            scenes: One scene per capture.
            poses: The bar's true pose per capture.
            rngs: The noise source per capture (``None``: noise-free).
            samples: Flat indices into a capture (``tx * n_rx * n_samples + rx * n_samples
                + sample``) to return; ``None`` returns whole captures. Noise lookups,
                rounding and clipping then run on those samples only.

        Returns:
            ADC counts, shape (B, n_tx, n_rx, n_samples), or (B, len(samples)).
        """
        B = len(scenes)
        if not (len(poses) == len(rngs) == B):
            raise ValueError(
                "scenes, poses and rngs must have one entry per capture; "
                f"got {B}, {len(poses)}, {len(rngs)}"
            )
        ch, amp, delay = self._batch_paths(scenes, poses)
        n_ch, n_samples = self.n * self.n, self.rig.n_samples
        bg = self.background.reshape(-1)
        if samples is None:
            flat = self._synthesize_flat(ch, amp, delay, B * n_ch).reshape(B, n_ch, self.stride)
            x = flat[:, :, :n_samples].reshape(B, -1)
            x += bg
        else:
            # Bins for each channel's window of requested samples only (a third of a gated
            # capture), widened by the pulse length so that no echo wraps into another.
            window = self._sample_window(np.asarray(samples, dtype=np.int64))
            flat = self._synthesize_flat(ch, amp, delay, B * n_ch, window)
            x = flat.reshape(B, -1)[:, window[2]]
            x += bg[samples]
        size = n_ch * n_samples
        if self.rig.noise_lsb > 0 and any(r is not None for r in rngs):
            # gaussian_noise's draws, per capture and in order; looked up where needed only.
            n_raw = -(-size // 4)
            picked = np.zeros(x.shape, dtype=np.uint16)
            pick = slice(0, size) if samples is None else samples
            for b, rng in enumerate(rngs):
                if rng is not None:
                    picked[b] = rng.bit_generator.random_raw(n_raw).view(np.uint16)[pick]
            noisy = np.array([r is not None for r in rngs])
            noise = np.take(_normal_table(), picked)
            noise *= np.float32(self.rig.noise_lsb)
            if noisy.all():
                x += noise
            else:
                x[noisy] += noise[noisy]
        np.rint(x, out=x)
        np.clip(x, self._lo, self._hi, out=x)
        return x.reshape(B, self.n, self.n, n_samples) if samples is None else x

    def _batch_paths(
        self, scenes: Sequence[Scene], poses: Sequence[Pose]
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """Paths of B captures, channels numbered ``b * n_tx * n_rx + tx * n_rx + rx``."""
        B, n_ch = len(scenes), self.n * self.n
        if self.second_order or (self.walls and any(s.walls for s in scenes)):
            # Walls and second order: scene by scene (still one synthesis for the batch).
            parts = [self.paths(s, p) for s, p in zip(scenes, poses, strict=True)]
            ch = np.concatenate([c + b * n_ch for b, (c, _, _) in enumerate(parts)])
            amp = np.concatenate([a for _, a, _ in parts])
            return ch, amp, np.concatenate([d for _, _, d in parts])
        K = max((len(s) for s in scenes), default=0)
        if K == 0:
            return np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
        world = np.zeros((B, K, 2))
        radii = np.full((B, K), 0.0125)
        valid = np.zeros((B, K), dtype=bool)
        for b, scene in enumerate(scenes):
            w, r = self._batch_scene_arrays(scene)
            k = len(r)
            world[b, :k] = w
            radii[b, :k] = r
            valid[b, :k] = True
        # _to_bar, vectorised over the batch (the same operations, so the same bits).
        heading = np.array([p.heading for p in poses])
        c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
        dx = world[:, :, 0] - np.array([p.x for p in poses])[:, None]
        dy = world[:, :, 1] - np.array([p.y for p in poses])[:, None]
        centers = np.empty((B, K, 2))
        centers[:, :, 0] = dx * c + dy * s
        centers[:, :, 1] = dy * c - dx * s
        centers[~valid] = _DUMMY_CENTER  # behind the bar: no directivity, shadows nothing
        geo = self._batch_legs(centers, radii, valid)
        ux, uy, dist = geo["ux"], geo["uy"], geo["dist"]  # (B, n, K)
        cos_bistatic = ux[:, :, None] * ux[:, None] + uy[:, :, None] * uy[:, None]  # (B, n, n, K)
        cos_inc = np.sqrt(np.maximum(0.5 + 0.5 * cos_bistatic, 0.0))
        a_cos = radii[:, None, None, :] * cos_inc
        r1 = np.maximum(dist[:, :, None, :] - a_cos, 1e-3)
        r2 = np.maximum(dist[:, None, :, :] - a_cos, 1e-3)
        rho = a_cos * r1 / (a_cos + 2.0 * r1)
        total = r1 + r2
        amp = np.sqrt(rho / ((rho + r2) * r1 * total))
        amp *= np.exp(-self.attenuation * total)
        dt = geo["directivity"] * geo["transmission"]
        amp *= dt[:, :, None, :] * dt[:, None, :, :]
        amp *= self.channel_amp[:, :, None]
        amp *= valid[:, None, None, :]
        ch = np.repeat(np.arange(B * n_ch), K)
        return ch, amp.ravel(), total.ravel() / self.c

    def _batch_scene_arrays(self, scene: Scene) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        # A batch holds many scenes for many steps: keep their arrays (and the scenes, so
        # that an id is not reused) until the cache grows past a few batches' worth.
        cache = self._batch_scenes
        hit = cache.get(id(scene))
        if hit is not None and hit[0] is scene:
            return hit[1], hit[2]
        if len(cache) >= 4096:
            cache.clear()
        cache[id(scene)] = (scene, scene.centers, scene.radii)
        return cache[id(scene)][1], cache[id(scene)][2]

    def _batch_legs(
        self, centers: NDArray[np.float64], radii: NDArray[np.float64], valid: NDArray[np.bool_]
    ) -> dict[str, NDArray[np.float64]]:
        """:meth:`_legs` over a padded batch of wall-free scenes, arrays (B, n, K)."""
        dx = centers[:, None, :, 0] - self._px[None]  # (B, n, K)
        dy = centers[:, None, :, 1] - self._py[None]
        dist = np.hypot(dx, dy)
        inv = 1.0 / dist
        ux = dx * inv
        uy = dy * inv
        directivity = _leg_directivity(self.ka, ux, uy, dist, radii[:, None, :])
        K = radii.shape[1]
        uxk, uyk = ux[..., None], uy[..., None]
        dxm, dym = dx[:, :, None, :], dy[:, :, None, :]
        d1 = uxk * dxm + uyk * dym  # (B, n, k, m)
        d2 = (dist - radii[:, None, :])[..., None] - d1
        between = (d1 > 0.0) & (d2 > 0.0) & valid[:, None, None, :] & self._not_self(K)[None]
        t = self._strip_product(d1, d2, uxk * dym - uyk * dxm, radii[:, None, None, :], between)
        return {"dist": dist, "ux": ux, "uy": uy, "directivity": directivity, "transmission": t}

    def _synthesize_flat(
        self,
        ch: NDArray[np.int64],
        amp: NDArray[np.float64],
        delay: NDArray[np.float64],
        n_channels: int,
        window: tuple[NDArray[np.int64], int, NDArray[np.int64]] | None = None,
    ) -> NDArray[np.float64]:
        """:meth:`_synthesize` for ``n_channels`` channels, flat (n_channels * stride,).

        With a ``window`` (see :meth:`_sample_window`), each channel's bins are the window's.
        """
        n_samples = self.rig.n_samples
        os_ = self.oversample
        # Silent paths (padding, late echoes, poles behind the bar) add exact zeros: skip them.
        m = np.rint(delay * (self.rig.sample_rate * os_)).astype(np.int64)
        n0 = -(-m // os_)
        audible = (amp != 0.0) & (n0 < n_samples)
        if window is None:
            length = self.stride
            start = ch * length + n0
        else:
            # Echoes that start in a channel's window; the others miss every kept sample.
            first, length, _ = window
            offset = n0 - first[ch % (self.n * self.n)]
            audible &= (offset >= 0) & (offset <= length - self.taps)
            start = ch * length + offset
        keep = np.flatnonzero(audible)
        values = self.table[n0[keep] * os_ - m[keep]]
        values *= amp[keep, None]
        index = start[keep, None] + self._tap_index
        flat = np.bincount(index.ravel(), weights=values.ravel(), minlength=n_channels * length)
        return flat.astype(np.float64, copy=False)  # weighted bincount is float64 already

    def _sample_window(
        self, samples: NDArray[np.int64]
    ) -> tuple[NDArray[np.int64], int, NDArray[np.int64]]:
        """Per-channel bins covering ``samples``: (first start kept, bins per channel, where).

        A channel's bins run from ``taps - 1`` before its first requested sample to its last
        one, so every echo start ``n0`` in ``[start, start + length - taps]`` lands inside
        and any other echo misses every requested sample. ``where`` indexes the requested
        samples in a capture's ``(n_channels, length)`` bins.
        """
        key = samples.tobytes()
        cached = self._window_cache
        if cached is not None and cached[0] == key:
            return cached[1]
        n_ch, n_samples = self.n * self.n, self.rig.n_samples
        channel, t = np.divmod(samples, n_samples)
        first = np.full(n_ch, n_samples, dtype=np.int64)
        last = np.full(n_ch, -1, dtype=np.int64)
        np.minimum.at(first, channel, t)
        np.maximum.at(last, channel, t)
        start = first - (self.taps - 1)
        length = int(np.max(last - start, initial=0)) + self.taps
        where = channel * length + (t - start[channel])
        window = (start, length, where)
        self._window_cache = (key, window)
        return window

    def expected(self, scene: Scene, pose: Pose) -> NDArray[np.float64]:
        """The noise-free echoes before crosstalk and the ADC, shape (n_tx, n_rx, n_samples)."""
        ch, amp, delay = self.paths(scene, pose)
        return self._synthesize(ch, amp, delay)

    def paths(
        self, scene: Scene, pose: Pose
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """Every echo path as (channel = tx * n_rx + rx, amplitude in counts, delay in s)."""
        world, radii = self._scene_arrays(scene)
        centers = self._to_bar(world, pose)
        walls = self._walls_in_bar(scene, pose)
        parts = []
        if len(radii):
            geo = self._legs(centers, radii, walls)
            parts.append(self._cylinder_paths(centers, radii, geo))
            if self.second_order and len(radii) > 1:
                parts.append(self._second_order_paths(centers, radii, geo))
        if self.walls and walls[0].shape[0]:
            parts.append(self._wall_paths(walls, centers, radii))
        if len(parts) == 1:
            return parts[0]
        if not parts:
            return np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
        ch = np.concatenate([p[0] for p in parts])
        amp = np.concatenate([p[1] for p in parts])
        delay = np.concatenate([p[2] for p in parts])
        return ch, amp, delay

    def _scene_arrays(self, scene: Scene) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        # Scenes are immutable: the env reads one scene for many steps, so keep the last
        # one's arrays (holding the scene keeps its id from being reused).
        cached = self._last_scene
        if cached is not None and cached[0] is scene:
            return cached[1], cached[2]
        world = scene.centers
        radii = scene.radii
        self._last_scene = (scene, world, radii)
        return world, radii

    @staticmethod
    def _to_bar(world: NDArray[np.float64], pose: Pose) -> NDArray[np.float64]:
        # Pose.to_bar, without building the rotation matrix on every call.
        c, s = math.cos(pose.heading), math.sin(pose.heading)
        dx = world[:, 0] - pose.x
        dy = world[:, 1] - pose.y
        out = np.empty_like(world)
        out[:, 0] = dx * c + dy * s
        out[:, 1] = dy * c - dx * s
        return out

    def occlusion(self, scene: Scene, pose: Pose) -> Occlusion:
        """Shadowing labels of every pole, from the transmission the echoes use."""
        n_cyl = len(scene)
        if n_cyl == 0:
            empty = np.zeros((self.n, self.n, 0))
            return Occlusion(empty, empty.astype(bool), np.zeros(0, dtype=bool))
        world, radii = self._scene_arrays(scene)
        geo = self._legs(self._to_bar(world, pose), radii, self._walls_in_bar(scene, pose))
        t = geo["transmission"]
        gain = t[:, None, :] * t[None, :, :]
        shadowed_paths = gain < 10.0 ** (SHADOW_THRESHOLD_DB / 20.0)
        shadowed = shadowed_paths.reshape(-1, n_cyl).mean(axis=0) > 0.5
        return Occlusion(gain, shadowed_paths, shadowed)

    # --------------------------------------------------------------- geometry
    def _walls_in_bar(
        self, scene: Scene, pose: Pose
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if not scene.walls:
            return np.zeros((0, 2)), np.zeros((0, 2))
        a = pose.to_bar(np.array([w.start for w in scene.walls], dtype=float))
        b = pose.to_bar(np.array([w.end for w in scene.walls], dtype=float))
        return a, b

    def _legs(
        self,
        centers: NDArray[np.float64],
        radii: NDArray[np.float64],
        walls: tuple[NDArray[np.float64], NDArray[np.float64]],
    ) -> dict[str, NDArray[np.float64]]:
        """Ranges, directions, directivity and shadowing of transducer -> pole legs."""
        dx = centers[:, 0] - self._px  # (n, K)
        dy = centers[:, 1] - self._py
        dist = np.hypot(dx, dy)
        inv = 1.0 / dist
        ux = dx * inv
        uy = dy * inv
        directivity = _leg_directivity(self.ka, ux, uy, dist, radii)
        # Leg t -> reflection point of k, and every pole m as a strip across it; only the
        # (t, k, m) with m between the leg's ends need the Fresnel integrals.
        uxk, uyk = ux[:, :, None], uy[:, :, None]
        dxm, dym = dx[:, None, :], dy[:, None, :]
        d1 = uxk * dxm + uyk * dym  # (n, k, m): distance along the leg
        d2 = (dist - radii)[:, :, None] - d1
        between = (d1 > 0.0) & (d2 > 0.0) & self._not_self(len(radii))
        t = self._strip_product(d1, d2, uxk * dym - uyk * dxm, radii, between)
        if walls[0].shape[0]:
            start = np.broadcast_to(self.positions[:, None, :], (*dist.shape, 2))
            end = centers[None] - radii[None, :, None] * np.stack([ux, uy], axis=-1)
            t = np.where(segments_cross(start, end, *walls), 0.0, t)
        return {"dist": dist, "ux": ux, "uy": uy, "directivity": directivity, "transmission": t}

    def _strip_product(
        self,
        d1: NDArray[np.float64],
        d2: NDArray[np.float64],
        h: NDArray[np.float64],
        radii: NDArray[np.float64],
        between: NDArray[np.bool_],
    ) -> NDArray[np.float64]:
        """Transmission of each leg: the product over poles m (last axis) of their strips.

        ``d1``/``d2`` are the distances along the leg before/after m, ``h`` the signed
        clearance of m's centre, ``radii`` m's radius (broadcast to ``d1``); only the legs
        with m ``between`` their ends need the Fresnel integrals.
        """
        idx = np.flatnonzero(between)
        if not idx.size:
            return np.ones(d1.shape[:-1])
        d1b = d1.ravel()[idx]
        d2b = d2.ravel()[idx]
        hb = h.ravel()[idx]
        ab = np.broadcast_to(radii, d1.shape).ravel()[idx]
        scale = np.sqrt((d1b + d2b) / (d1b * d2b) * (2.0 / self.wavelength))
        strip = np.ones(d1.size)
        strip[idx] = strip_transmission((hb - ab) * scale, (hb + ab) * scale)
        return strip.reshape(d1.shape).prod(axis=-1)

    @staticmethod
    @lru_cache(maxsize=64)
    def _not_self(k: int) -> NDArray[np.bool_]:
        return ~np.eye(k, dtype=bool)[None]

    def _cylinder_paths(
        self,
        centers: NDArray[np.float64],
        radii: NDArray[np.float64],
        geo: dict[str, NDArray[np.float64]],
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        ux, uy, dist = geo["ux"], geo["uy"], geo["dist"]
        cos_bistatic = ux[:, None] * ux[None] + uy[:, None] * uy[None]
        cos_inc = np.sqrt(np.maximum(0.5 + 0.5 * cos_bistatic, 0.0))
        a_cos = radii * cos_inc
        r1 = np.maximum(dist[:, None, :] - a_cos, 1e-3)
        r2 = np.maximum(dist[None, :, :] - a_cos, 1e-3)
        rho = a_cos * r1 / (a_cos + 2.0 * r1)  # 1/rho = 1/r1 + 2/(a cos i)
        total = r1 + r2
        amp = np.sqrt(rho / ((rho + r2) * r1 * total))
        amp *= np.exp(-self.attenuation * total)
        dt = geo["directivity"] * geo["transmission"]
        amp *= dt[:, None, :] * dt[None, :, :]
        amp *= self.channel_amp[:, :, None]
        return self._channels(len(radii)), amp.ravel(), total.ravel() / self.c

    def _channels(self, per_channel: int) -> NDArray[np.int64]:
        """Channel index of each path when every channel has ``per_channel`` paths."""
        ch = self._channel_cache.get(per_channel)
        if ch is None:
            ch = np.repeat(np.arange(self.n * self.n), per_channel)
            self._channel_cache[per_channel] = ch
        return ch

    def _second_order_paths(
        self,
        centers: NDArray[np.float64],
        radii: NDArray[np.float64],
        geo: dict[str, NDArray[np.float64]],
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """Second-order paths tx -> pole k -> pole l -> rx, chained astigmatic optics."""
        k = len(radii)
        unit, dist = np.stack([geo["ux"], geo["uy"]], axis=-1), geo["dist"]
        dkl = centers[None, :, :] - centers[:, None, :]  # (k, l, 2): from k to l
        skl = np.sqrt(np.einsum("kli,kli->kl", dkl, dkl))
        ekl = dkl / np.maximum(skl, 1e-9)[..., None]
        # At k: incoming from tx (direction -unit[i,k]) and leaving towards l.
        cos_k = np.sqrt(np.clip(0.5 * (1.0 - np.einsum("ikc,klc->ikl", unit, ekl)), 0.0, 1.0))
        # At l: arriving from k (leaving towards -ekl) and going to rx (-unit[j,l]).
        cos_l = np.sqrt(np.clip(0.5 * (1.0 + np.einsum("jlc,klc->jkl", unit, ekl)), 0.0, 1.0))
        ak = radii[None, :, None] * cos_k  # (i, k, l)
        al = radii[None, None, :] * cos_l  # (j, k, l)
        r1 = np.maximum(dist[:, :, None] - ak, 1e-3)  # (i, k, l)
        r2 = np.maximum(dist[:, None, :] - al, 1e-3)  # (j, k, l)
        r12 = np.maximum(skl[None, None] - ak[:, None] - al[None, :], 1e-3)  # (i, j, k, l)
        rho1 = ak * r1 / (ak + 2.0 * r1)
        rin = rho1[:, None] + r12
        rho2 = al[None] * rin / (al[None] + 2.0 * rin)
        total = r1[:, None] + r12 + r2[None]
        amp = np.sqrt(
            rho1[:, None] / (rho1[:, None] + r12) * rho2 / (rho2 + r2[None]) / (r1[:, None] * total)
        )
        amp *= np.exp(-self.attenuation * total)
        dt = geo["directivity"] * geo["transmission"]
        amp *= dt[:, None, :, None] * dt[None, :, None, :]
        amp *= self.channel_amp[:, :, None, None]
        off = ~np.eye(k, dtype=bool)
        amp = amp[:, :, off]
        total = total[:, :, off]
        ch = np.repeat(np.arange(self.n * self.n), k * (k - 1))
        return ch, amp.ravel(), total.ravel() / self.c

    def _wall_paths(
        self,
        walls: tuple[NDArray[np.float64], NDArray[np.float64]],
        centers: NDArray[np.float64],
        radii: NDArray[np.float64],
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """Image-source echoes of plane walls: p0 / (r1 + r2) at the specular point."""
        a, b = walls
        along = b - a
        wlen = np.sqrt(np.einsum("wi,wi->w", along, along))
        normal = np.stack([-along[:, 1], along[:, 0]], axis=1) / wlen[:, None]
        side = np.einsum("nwi,wi->nw", self.positions[:, None, :] - a[None], normal)  # (n, w)
        si = side[:, None, :]
        sj = side[None, :, :]
        same = si * sj > 0.0
        s = si / np.where(same, si + sj, 1.0)  # fraction of the way from tx to rx's image
        image = self.positions[:, None, :] - 2.0 * side[..., None] * normal[None]  # (n, w, 2)
        vec = image[None, :, :, :] - self.positions[:, None, None, :]  # (i, j, w, 2)
        total = np.sqrt(np.einsum("ijwc,ijwc->ijw", vec, vec))
        spec = self.positions[:, None, None, :] + s[..., None] * vec
        u = np.einsum("ijwc,wc->ijw", spec - a[None, None], along) / wlen**2
        valid = same & (u >= 0.0) & (u <= 1.0)
        to_tx = spec - self.positions[:, None, None, :]
        to_rx = spec - self.positions[None, :, None, :]
        cos_tx = to_tx[..., 0] / np.maximum(np.hypot(to_tx[..., 0], to_tx[..., 1]), 1e-9)
        cos_rx = to_rx[..., 0] / np.maximum(np.hypot(to_rx[..., 0], to_rx[..., 1]), 1e-9)
        amp = piston_directivity(self.ka, cos_tx) * piston_directivity(self.ka, cos_rx)
        amp *= np.exp(-self.attenuation * total) / np.maximum(total, 1e-3)
        if len(radii):
            tx_pos = np.broadcast_to(self.positions[:, None, None, :], spec.shape)
            t_in = leg_transmission(tx_pos, spec, centers, radii, self.wavelength)
            # Reciprocity: the specular point of (i, j) is that of (j, i), and a strip's
            # transmission is the same both ways along a leg, so out(i, j) = in(j, i).
            amp *= t_in * t_in.transpose(1, 0, 2)
        amp *= valid * self.channel_amp[:, :, None]
        nw = a.shape[0]
        ch = np.repeat(np.arange(self.n * self.n), nw)
        return ch, amp.ravel(), total.ravel() / self.c

    # -------------------------------------------------------------- synthesis
    def _synthesize(
        self,
        ch: NDArray[np.int64],
        amp: NDArray[np.float64],
        delay: NDArray[np.float64],
        background: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64]:
        n_samples = self.rig.n_samples
        os_ = self.oversample
        m = np.rint(delay * (self.rig.sample_rate * os_)).astype(np.int64)
        n0 = -(-m // os_)
        phase = n0 * os_ - m
        # Echoes past the record write nowhere: their start is clamped into the padding.
        late = n0 >= n_samples
        if late.any():
            n0[late] = n_samples
            amp = amp * ~late
        start = ch * self.stride + n0
        index = start[:, None] + self._tap_index
        values = self.table[phase]
        values *= amp[:, None]
        flat = np.bincount(
            index.ravel(), weights=values.ravel(), minlength=self.n * self.n * self.stride
        ).astype(np.float64, copy=False)  # weighted bincount is float64 already
        out = flat.reshape(self.n, self.n, self.stride)[:, :, :n_samples]
        return out + background if background is not None else out.copy()

    def _crosstalk(self) -> NDArray[np.float64]:
        """Deterministic background: drive feedthrough on tx == rx, coupling at d / c."""
        r = self.rig
        d = np.linalg.norm(self.positions[:, None, :] - self.positions[None, :, :], axis=-1)
        nearest = np.min(np.where(self._eye, np.inf, d)) if self.n > 1 else 1.0
        level = np.where(
            self._eye,
            r.feedthrough_level,
            r.crosstalk_level * nearest / np.where(self._eye, 1.0, d),
        )
        amp = (level * r.full_scale).ravel()
        ch = np.arange(self.n * self.n)
        return self._synthesize(ch, amp, d.ravel() / self.c)


def _leg_directivity(
    ka: float,
    ux: NDArray[np.float64],
    uy: NDArray[np.float64],
    dist: NDArray[np.float64],
    radii: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Piston directivity of each transducer -> pole leg (directivity.py, inlined for speed).

    sin(theta) = |uy| for a +x-facing face; a pole behind the face, or one the transducer
    stands inside, gets 0.
    """
    x = np.abs(uy)
    x *= ka
    np.maximum(x, 1e-8, out=x)
    directivity = j1(x)
    directivity *= 2.0
    directivity /= x
    directivity *= (ux > 0.0) & (dist > radii)
    return directivity


@lru_cache(maxsize=1)
def _normal_table() -> NDArray[np.float32]:
    # Inverse CDF at the centres of 65536 equal-probability bins: N(0, 1) to 4.3 sigma.
    table = ndtri((np.arange(65536) + 0.5) / 65536).astype(np.float32)
    table.setflags(write=False)
    return table


def gaussian_noise(
    rng: np.random.Generator, shape: tuple[int, ...], sigma: float
) -> NDArray[np.float32]:
    """Gaussian noise from 16-bit uniform draws of ``rng`` through an inverse-CDF table.

    Seven times faster than ``rng.standard_normal`` at 16k values (the simulator's main
    cost otherwise). The table's truncation at 4.3 sigma and its 2^-16 probability steps are
    invisible once the ADC rounds the noise to whole LSBs.

    Args:
        rng: The source of every random bit.
        shape: Output shape.
        sigma: Standard deviation.

    Returns:
        float32 noise of the given shape.
    """
    size = math.prod(shape)
    raw = rng.bit_generator.random_raw(-(-size // 4)).view(np.uint16)[:size]
    noise = np.take(_normal_table(), raw).reshape(shape)
    noise *= np.float32(sigma)
    return noise


@lru_cache(maxsize=8)
def _cached(rig: Rig, medium: Medium, walls: bool, second_order: bool) -> EchoSimulator:
    return EchoSimulator(rig, medium, walls=walls, second_order=second_order)


def echoes(
    scene: Scene,
    pose: Pose,
    rng: np.random.Generator | None = None,
    rig: Rig | None = None,
    medium: Medium | None = None,
    *,
    walls: bool = True,
    second_order: bool = False,
) -> NDArray[np.float64]:
    """The raw full-matrix capture of ``scene`` with the bar at ``pose``.

    Args:
        scene: Obstacles in world coordinates (any position, off-grid included).
        pose: The bar's pose in the world.
        rng: Source of the analogue noise; ``None`` gives a noise-free, deterministic capture.
        rig: The bar; :meth:`Rig.paper` by default.
        medium: The air; 20 C, 50% RH, 101.325 kPa by default.
        walls: Include wall echoes.
        second_order: Include pole-to-pole second-order reflections.

    Returns:
        Signed, quantised ADC counts (float64), shape (n_tx, n_rx, n_samples).
    """
    sim = _cached(rig or Rig.paper(), medium or Medium(), walls, second_order)
    return sim.acquire(scene, pose, rng)


def occlusion(
    scene: Scene, pose: Pose, rig: Rig | None = None, medium: Medium | None = None
) -> Occlusion:
    """Shadowing labels of every pole in ``scene`` seen from ``pose`` (see :class:`Occlusion`)."""
    return _cached(rig or Rig.paper(), medium or Medium(), True, False).occlusion(scene, pose)
