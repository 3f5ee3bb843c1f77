"""The acoustic simulator: full-matrix echoes of poles and walls seen by a sonar bar.

Every echo path (transmitter, receiver, reflector) is an amplitude and a delay; the capture
is the sum of the precomputed two-way pulse placed at each delay (gathered from a 32-times
oversampled table), plus the rig's deterministic crosstalk, analogue noise and the ADC's
rounding and clipping. The pole legs, first-order pole echoes, the synthesis and the ADC
are compiled loops (:mod:`sonar_env.acoustics.kernels`): a wall-free capture is one call.
Wall and second-order paths are computed in numpy on the kernels' leg geometry.

Physics (BRIEF section 5): time of flight at the speed of sound of :class:`Medium`;
spherical spreading; ISO 9613-1 absorption over the path; baffled-piston directivity on
transmit and on receive, read at each path's specular point (or, in the legacy model,
toward the pole's centre: :class:`~sonar_env.acoustics.physics.PhysicsModel`); a rigid
cylinder's geometric-optics echo; image-source walls; optional second-order pole-to-pole
reflections; soft Fresnel shadows (:mod:`sonar_env.acoustics.shadowing`); analogue noise
shaped by the receive resonance (or white).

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
from functools import cached_property, lru_cache
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtri

from sonar_env.acoustics import kernels
from sonar_env.acoustics.directivity import piston_directivity
from sonar_env.acoustics.medium import Medium
from sonar_env.acoustics.physics import PhysicsModel
from sonar_env.acoustics.pulse import (
    OVERSAMPLE,
    cached_pulse_table,
    receive_band_filter,
    receive_band_warmup,
)
from sonar_env.acoustics.rig import Rig
from sonar_env.acoustics.shadowing import leg_transmission, segments_cross
from sonar_env.geometry import Pose
from sonar_env.scene import Scene

#: Where a capture's noise comes from: a generator, a key :func:`noise_key` already drew
#: from one, or None (noise-free).
NoiseSource = np.random.Generator | int | None

#: A path is labelled shadowed when its two-way amplitude is below -10 dB (0.32) of the
#: unshadowed echo: a pole 2.5-5 cm in front on the same axis takes it to -8..-13 dB per leg.
SHADOW_THRESHOLD_DB = -10.0


class RigTerms(NamedTuple):
    """What a capture takes from its simulator (:meth:`EchoSimulator.acquire_each`).

    Attributes:
        shape: Everything the simulators of one compiled call must share (positions, pulse
            table, rates, ADC, physics): simulators with equal ``shape`` mix in one call.
        ka: Wavenumber times aperture radius.
        wavelength: Metres.
        channel_amp: Per (tx, rx) amplitude, counts.
        attenuation: Absorption, 1/m of amplitude.
        c: Speed of sound, m/s.
        background: The rig's crosstalk, flat.
        sigma: Noise std, counts.
        band: The receive-band recursion times sigma (empty: white noise).
    """

    shape: tuple[Any, ...]
    ka: float
    wavelength: float
    channel_amp: NDArray[np.float64]
    attenuation: float
    c: float
    background: NDArray[np.float64]
    sigma: float
    band: NDArray[np.float64]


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
        physics: Directivity at the specular point or the centre, band or white noise;
            ``PhysicsModel()`` (the current model: specular, white noise) by default,
            ``PhysicsModel.legacy()`` for the captures of before issue 15, bit for bit.
    """

    def __init__(
        self,
        rig: Rig | None = None,
        medium: Medium | None = None,
        walls: bool = True,
        second_order: bool = False,
        oversample: int = OVERSAMPLE,
        *,
        physics: PhysicsModel | None = None,
    ) -> None:
        if int(oversample) != oversample or oversample < 1:
            raise ValueError(f"oversample must be a positive integer, got {oversample}")
        if physics is not None and not isinstance(physics, PhysicsModel):
            raise ValueError(
                f"physics must be a PhysicsModel (PhysicsModel() or PhysicsModel.legacy()), "
                f"got {physics!r}"
            )
        self.rig = rig if rig is not None else Rig.paper()
        self.medium = medium if medium is not None else Medium()
        self.walls = bool(walls)
        self.second_order = bool(second_order)
        self.oversample = int(oversample)
        self.physics = physics if physics is not None else PhysicsModel()
        self._specular = self.physics.directivity == "specular"
        r = self.rig
        self.c = self.medium.speed_of_sound
        self.wavelength = self.c / r.center_frequency_hz
        # ISO 9613-1 gives dB/m on the pressure level: amplitude factor exp(-att * r).
        self.attenuation = (
            self.medium.absorption_db_per_m(r.center_frequency_hz) * math.log(10) / 20
        )
        self.ka = 2.0 * math.pi / self.wavelength * r.aperture_radius
        self.table = cached_pulse_table(r, self.oversample)
        self.taps = self.table.shape[1]
        self.n = r.n_transducers
        self.positions = r.position_array
        self._px = np.ascontiguousarray(self.positions[:, 0])
        self._py = np.ascontiguousarray(self.positions[:, 1])
        self.channel_amp = r.source_counts * r.channel_gains
        self._rate = r.sample_rate * self.oversample
        self._eye = np.eye(self.n, dtype=bool)
        self.background = self._crosstalk()
        self._background_flat = self.background.reshape(-1)
        # The rig and air as the capture kernels take them.
        self._capture_constants: kernels.RigConstants = (
            self._px,
            self._py,
            self.ka,
            self.wavelength,
            self.channel_amp,
            self.attenuation,
            self.c,
            self.table,
            self._rate,
            self.oversample,
        )
        self._channel_cache: dict[int, NDArray[np.int64]] = {}
        self._scenes: dict[
            int, tuple[Scene, tuple[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]
        ] = {}
        self._all_samples = np.arange(self.n * self.n * r.n_samples)
        self._all_samples.setflags(write=False)  # typed as the sensor's (read-only) gate
        self._shadow_gain = 10.0 ** (SHADOW_THRESHOLD_DB / 20.0)
        self._lo = -float(r.full_scale)
        self._hi = float(r.full_scale - 1)
        # Receive-band noise: the recursion's input taps carry sigma; empty for white noise.
        self._band = np.zeros(0)
        if self.physics.noise == "band":
            self._band = receive_band_filter(r) * np.array([r.noise_lsb, r.noise_lsb, 1.0, 1.0])
        self._warmup = receive_band_warmup(r)
        self._tops: dict[int, tuple[NDArray[np.int64], int]] = {}
        # acquire_each's backgrounds of the simulators it mixes (see _backgrounds).
        self._pool: NDArray[np.float64] | None = None
        self._pool_rows: dict[int, tuple[int, RigTerms]] = {}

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
        return self.acquire_batch([scene], [pose], [rng])[0]

    def acquire_batch(
        self,
        scenes: Sequence[Scene],
        poses: Sequence[Pose],
        rngs: Sequence[NoiseSource],
        samples: NDArray[np.int64] | None = None,
    ) -> NDArray[np.float64]:
        """Captures of B scenes at once; capture b equals ``acquire(scenes[b], poses[b], rngs[b])``.

        Each capture's noise comes from its own generator, drawn exactly as :meth:`acquire`
        draws it, so the generators end in the same state.

        Args:
            scenes: One scene per capture.
            poses: The bar's true pose per capture.
            rngs: The noise source per capture: a generator, the key :func:`noise_key`
                already drew from one (the capture is then that generator's, and the
                generator is not touched here), or ``None`` (noise-free).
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
        picked = self._picked(samples)
        out = np.empty((B, picked.size))
        if B == 0:
            pass
        elif self.second_order or (self.walls and any(sc.walls for sc in scenes)):
            for b in range(B):
                echoes = self._echo_sum(scenes[b], poses[b]).reshape(-1)
                self._digitize(out[b], echoes, picked, rngs[b])
        else:
            self._first_order_batch(out, picked, scenes, poses, rngs)
        return out.reshape(B, self.n, self.n, self.rig.n_samples) if samples is None else out

    @cached_property
    def rig_terms(self) -> RigTerms:
        """This simulator's :class:`RigTerms` (computed once: a simulator is immutable)."""
        r = self.rig
        shape = (
            self._px.tobytes(),
            self._py.tobytes(),
            self.table.shape,
            self.table.tobytes(),
            self._rate,
            self.oversample,
            self._lo,
            self._hi,
            r.n_samples,
            self._specular,
            self._band.size,
            self._warmup,
            self.walls,
            self.second_order,
        )
        return RigTerms(
            shape,
            self.ka,
            self.wavelength,
            self.channel_amp,
            self.attenuation,
            self.c,
            self._background_flat,
            float(r.noise_lsb),
            self._band,
        )

    def acquire_each(
        self,
        simulators: Sequence[EchoSimulator],
        scenes: Sequence[Scene],
        poses: Sequence[Pose],
        rngs: Sequence[NoiseSource],
        samples: NDArray[np.int64] | None = None,
    ) -> NDArray[np.float64]:
        """Captures each by its own simulator: capture b is ``simulators[b].acquire_batch``'s.

        A domain-randomised batch has one simulator per sub-env (its own air and gains);
        the wall-free first-order captures of simulators that share this one's
        :attr:`RigTerms.shape` are one compiled call (issue 25: one call per sub-env
        before), bit for bit; the others go through their own simulator's
        :meth:`acquire_batch`, one group per simulator.

        Args:
            simulators: One simulator per capture (this one among them or not).
            scenes: One scene per capture.
            poses: The bar's true pose per capture.
            rngs: The noise source per capture (see :meth:`acquire_batch`).
            samples: Flat indices into a capture to return; None: whole captures.

        Returns:
            ADC counts, shape (B, len(samples)), or (B, n_tx, n_rx, n_samples).
        """
        B = len(scenes)
        if not (len(simulators) == len(poses) == len(rngs) == B):
            raise ValueError(
                "simulators, scenes, poses and rngs must have one entry per capture; "
                f"got {len(simulators)}, {B}, {len(poses)}, {len(rngs)}"
            )
        picked = self._picked(samples)
        out = np.empty((B, picked.size))
        shape = self.rig_terms.shape
        mixed: list[int] = []
        rest: dict[int, list[int]] = {}
        for b, sim in enumerate(simulators):
            terms = sim.rig_terms
            first_order = not terms.shape[-1] and not (terms.shape[-2] and scenes[b].walls)
            if first_order and terms.shape == shape:
                mixed.append(b)
            else:
                rest.setdefault(id(sim), []).append(b)
        if mixed:
            self._first_order_mixed(
                out,
                picked,
                mixed,
                [simulators[b].rig_terms for b in mixed],
                scenes,
                poses,
                rngs,
            )
        for members in rest.values():
            out[members] = simulators[members[0]].acquire_batch(
                [scenes[b] for b in members],
                [poses[b] for b in members],
                [rngs[b] for b in members],
                picked,
            )
        return out.reshape(B, self.n, self.n, self.rig.n_samples) if samples is None else out

    def _picked(self, samples: NDArray[np.int64] | None) -> NDArray[np.int64]:
        """The flat sample indices a batch returns: ``samples``, or every one for None."""
        if samples is None:
            return self._all_samples
        # The bounds are checked by the kernel, as it reads (cheaper than min and max).
        picked = np.ascontiguousarray(samples, dtype=np.int64)
        if picked.ndim != 1:
            size = self.n * self.n * self.rig.n_samples
            raise ValueError(f"samples must be flat indices in [0, {size}) of a capture")
        return picked

    def _backgrounds(self, terms: list[RigTerms]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """The crosstalk of each of ``terms`` in a pool kept between calls, and its rows.

        A batch's simulators change only as episodes start, a few a step: copying every
        one's background (512 kB each) into a fresh array each call would cost more than
        the calls it saves, so the pool keeps the rows it holds and copies in the new ones.

        Returns:
            The pool, and the row of each of ``terms``.
        """
        size = terms[0].background.size
        pool = self._pool
        if pool is None or pool.shape[0] < len(terms) or pool.shape[1] != size:
            pool = self._pool = np.empty((max(2 * len(terms), 8), size))
            self._pool_rows = {}
        held: dict[int, tuple[int, RigTerms]] = {}
        order = np.empty(len(terms), dtype=np.int64)
        missing = []
        for i, t in enumerate(terms):
            hit = self._pool_rows.get(id(t))
            if hit is not None and hit[1] is t:
                held[id(t)] = hit
                order[i] = hit[0]
            else:
                missing.append(i)
        # The rows of terms this call does not use are free again.
        free = iter(sorted(set(range(pool.shape[0])) - {r for r, _ in held.values()}))
        for i in missing:
            r = next(free)
            pool[r] = terms[i].background
            held[id(terms[i])] = (r, terms[i])
            order[i] = r
        self._pool_rows = held
        return pool, order

    def _first_order_mixed(
        self,
        out: NDArray[np.float64],
        samples: NDArray[np.int64],
        rows: list[int],
        terms: list[RigTerms],
        scenes: Sequence[Scene],
        poses: Sequence[Pose],
        rngs: Sequence[NoiseSource],
    ) -> None:
        """Captures ``rows`` of :meth:`acquire_each`, each with its own terms: one call."""
        models: dict[int, int] = {}
        model = np.empty(len(rows), dtype=np.int64)
        unique: list[RigTerms] = []
        for i, t in enumerate(terms):
            key = id(t)
            if key not in models:
                models[key] = len(unique)
                unique.append(t)
            model[i] = models[key]
        arrays = [self._scene_arrays(scenes[b]) for b in rows]
        offsets = np.zeros(len(rows) + 1, dtype=np.int64)
        np.cumsum([len(r) for _, r in arrays], out=offsets[1:])
        wx = np.concatenate([xy[0] for xy, _ in arrays])
        wy = np.concatenate([xy[1] for xy, _ in arrays])
        radii = np.concatenate([r for _, r in arrays])
        pose = np.array(
            [(p.x, p.y, math.cos(p.heading), math.sin(p.heading)) for p in (poses[b] for b in rows)]
        ).reshape(len(rows), 4)
        # Each capture's own rig decides whether it is noisy, as in acquire_batch.
        noisy = np.array(
            [rngs[b] is not None and t.sigma > 0 for b, t in zip(rows, terms, strict=True)]
        )
        keys = np.array([capture_key(rngs[b]) for b in rows], dtype=np.uint64)
        part = np.empty((len(rows), samples.size))
        pool, pool_rows = self._backgrounds(unique)
        outside = kernels.first_order_mixed(
            part,
            samples,
            offsets,
            wx,
            wy,
            radii,
            pose,
            model,
            self._px,
            self._py,
            np.array([t.ka for t in unique]),
            np.array([t.wavelength for t in unique]),
            np.stack([t.channel_amp for t in unique]),
            np.array([t.attenuation for t in unique]),
            np.array([t.c for t in unique]),
            self.table,
            self._rate,
            self.oversample,
            pool,
            pool_rows,
            noisy,
            keys,
            _normal_table(),
            np.array([t.sigma for t in unique]),
            self._lo,
            self._hi,
            self.rig.n_samples,
            self._specular,
            np.stack([t.band for t in unique]),
            self._warmup,
            self._noise_top(samples),
        )
        if outside:
            size = self.n * self.n * self.rig.n_samples
            raise ValueError(
                f"samples must be flat indices in [0, {size}) of a capture; "
                f"{outside // len(rows)} of them are not"
            )
        out[rows] = part

    def _first_order_batch(
        self,
        out: NDArray[np.float64],
        samples: NDArray[np.int64],
        scenes: Sequence[Scene],
        poses: Sequence[Pose],
        rngs: Sequence[NoiseSource],
    ) -> None:
        """:meth:`acquire_batch` of wall-free first-order scenes in one compiled call."""
        B, size = len(scenes), self.n * self.n * self.rig.n_samples
        arrays = [self._scene_arrays(sc) for sc in scenes]
        if B == 1:
            # One capture (a sensor's gated reading, every env step): no concatenation.
            (wx, wy), radii = arrays[0]
            offsets = np.array([0, len(radii)], dtype=np.int64)
        else:
            offsets = np.zeros(B + 1, dtype=np.int64)
            np.cumsum([len(r) for _, r in arrays], out=offsets[1:])
            wx = np.concatenate([xy[0] for xy, _ in arrays])
            wy = np.concatenate([xy[1] for xy, _ in arrays])
            radii = np.concatenate([r for _, r in arrays])
        pose = np.array([(p.x, p.y, math.cos(p.heading), math.sin(p.heading)) for p in poses])
        noise = self.rig.noise_lsb > 0
        noisy = np.array([r is not None and noise for r in rngs])
        keys = np.array([capture_key(r) for r in rngs], dtype=np.uint64)
        outside = kernels.first_order_batch(
            out,
            samples,
            offsets,
            wx,
            wy,
            radii,
            pose,
            self._capture_constants,
            self._background_flat,
            noisy,
            keys,
            _normal_table(),
            self.rig.noise_lsb,
            self._lo,
            self._hi,
            self.rig.n_samples,
            self._specular,
            self._band,
            self._warmup,
            self._noise_top(samples),
        )
        if outside:
            raise ValueError(
                f"samples must be flat indices in [0, {size}) of a capture; "
                f"{outside // B} of them are not"
            )

    def expected(self, scene: Scene, pose: Pose) -> NDArray[np.float64]:
        """The noise-free echoes before crosstalk and the ADC, shape (n_tx, n_rx, n_samples)."""
        return self._echo_sum(scene, pose).reshape(self.n, self.n, self.rig.n_samples)

    def paths(
        self, scene: Scene, pose: Pose
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """Every echo path as (channel = tx * n_rx + rx, amplitude in counts, delay in s)."""
        (wx, wy), radii = self._scene_arrays(scene)
        centers = self._to_bar(wx, wy, pose)
        walls = self._walls_in_bar(scene, pose)
        parts = []
        if len(radii):
            geo = self._legs(centers, radii, walls)
            if self._specular:
                gain = geo["transmission"]
                pair = kernels.specular_directivity(*centers, radii, self._px, self._py, self.ka)
            else:
                gain = geo["directivity"] * geo["transmission"]
                pair = np.empty((0, 0, 0))
            amp, delay = kernels.cylinder_paths(
                geo["dist"],
                geo["ux"],
                geo["uy"],
                gain,
                radii,
                self.channel_amp,
                self.attenuation,
                self.c,
                pair,
            )
            parts.append((self._channels(len(radii)), amp.ravel(), delay.ravel()))
            if self.second_order and len(radii) > 1:
                parts.append(self._second_order_paths(np.stack(centers, axis=1), radii, geo))
        if self.walls and walls[0].shape[0]:
            parts.append(self._wall_paths(walls, np.stack(centers, axis=1), radii))
        if len(parts) == 1:
            return parts[0]
        if not parts:
            return np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
        ch = np.concatenate([p[0] for p in parts])
        amp = np.concatenate([p[1] for p in parts])
        delay = np.concatenate([p[2] for p in parts])
        return ch, amp, delay

    def _echo_sum(self, scene: Scene, pose: Pose) -> NDArray[np.float64]:
        """The noise-free echoes, (n_tx * n_rx, n_samples), in a new array."""
        out = np.zeros((self.n * self.n, self.rig.n_samples))
        if self.second_order or (self.walls and scene.walls):
            ch, amp, delay = self.paths(scene, pose)
            kernels.synthesize(out, ch, amp, delay, self.table, self._rate, self.oversample)
            return out
        # The common case, poles only: the whole path computation is one compiled call.
        (wx, wy), radii = self._scene_arrays(scene)
        cx, cy = self._to_bar(wx, wy, pose)
        kernels.first_order_capture(out, cx, cy, radii, self._capture_constants, self._specular)
        return out

    def _digitize(
        self,
        out: NDArray[np.float64],
        echoes: NDArray[np.float64],
        samples: NDArray[np.int64],
        rng: NoiseSource,
    ) -> None:
        """``out[i]``: sample ``samples[i]`` of the flat ``echoes`` through the rig and ADC.

        The capture's noise key is drawn whichever samples are kept (one draw of ``rng``),
        so the kept samples' noise and the generator's next state are those of a whole capture.
        """
        size = echoes.size
        noisy = rng is not None and self.rig.noise_lsb > 0
        outside = kernels.digitize(
            out,
            echoes,
            samples,
            self._background_flat,
            noisy,
            np.uint64(capture_key(rng)),
            _normal_table(),
            self.rig.noise_lsb,
            self._lo,
            self._hi,
            self._band,
            self._warmup,
            self._noise_top(samples),
            self.rig.n_samples,
        )
        if outside:
            raise ValueError(
                f"samples must be flat indices in [0, {size}) of a capture; "
                f"{outside} of them are not"
            )

    def _noise_top(self, samples: NDArray[np.int64]) -> int:
        """How far the band noise must run: the latest within-channel index kept, plus one.

        Whole captures run to the end; a read-only gate (a sensor's) is looked at once.
        """
        n = self.rig.n_samples
        if not self._band.size or samples is self._all_samples or samples.size == 0:
            return n
        hit = self._tops.get(id(samples))
        if hit is not None and hit[0] is samples:
            return hit[1]
        top = int((samples % n).max()) + 1
        if not samples.flags.writeable:
            if len(self._tops) >= 64:
                self._tops.clear()
            self._tops[id(samples)] = (samples, top)
        return top

    def _scene_arrays(
        self, scene: Scene
    ) -> tuple[tuple[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]:
        """``(x, y), radii`` of the poles, contiguous, cached per scene.

        Scenes are immutable: an env reads one scene for many steps, and a batch a few
        hundred. The cache holds the scenes themselves, so that an id is not reused while
        its entry lives; it is emptied when it grows past a few batches' worth.
        """
        cache = self._scenes
        hit = cache.get(id(scene))
        if hit is not None and hit[0] is scene:
            return hit[1], hit[2]
        if len(cache) >= 4096:
            cache.clear()
        world = scene.centers
        xy = (np.ascontiguousarray(world[:, 0]), np.ascontiguousarray(world[:, 1]))
        # Own, writable copies: a kernel is compiled once per argument type, and numba
        # types a read-only array (the scene's cached ones) apart from a writable one.
        radii = np.array(scene.radii, dtype=np.float64)
        cache[id(scene)] = (scene, xy, radii)
        return xy, radii

    @staticmethod
    def _to_bar(
        wx: NDArray[np.float64], wy: NDArray[np.float64], pose: Pose
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        # Pose.to_bar, without building the rotation matrix on every call.
        c, s = math.cos(pose.heading), math.sin(pose.heading)
        dx = wx - pose.x
        dy = wy - pose.y
        return dx * c + dy * s, dy * c - dx * s

    def shadowed(self, scene: Scene, pose: Pose) -> NDArray[np.bool_]:
        """``occlusion(scene, pose).shadowed``: the per-pole labels alone, faster.

        The scenario generator asks this of every candidate scene.
        """
        if len(scene) == 0:
            return np.zeros(0, dtype=bool)
        if scene.walls:
            return np.asarray(self.occlusion(scene, pose).shadowed, dtype=bool)
        (wx, wy), radii = self._scene_arrays(scene)
        cx, cy = self._to_bar(wx, wy, pose)
        return kernels.shadowed_poles(
            cx, cy, radii, self._px, self._py, self.ka, self.wavelength, self._shadow_gain
        )

    def occlusion(self, scene: Scene, pose: Pose) -> Occlusion:
        """Shadowing labels of every pole, from the transmission the echoes use."""
        n_cyl = len(scene)
        if n_cyl == 0:
            empty = np.zeros((self.n, self.n, 0))
            return Occlusion(empty, empty.astype(bool), np.zeros(0, dtype=bool))
        (wx, wy), radii = self._scene_arrays(scene)
        geo = self._legs(self._to_bar(wx, wy, pose), radii, self._walls_in_bar(scene, pose))
        t = geo["transmission"]
        gain = t[:, None, :] * t[None, :, :]
        shadowed_paths = gain < self._shadow_gain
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
        centers: tuple[NDArray[np.float64], NDArray[np.float64]],
        radii: NDArray[np.float64],
        walls: tuple[NDArray[np.float64], NDArray[np.float64]],
    ) -> dict[str, NDArray[np.float64]]:
        """Ranges, directions, directivity and shadowing of transducer -> pole legs."""
        cx, cy = centers
        dist, ux, uy, directivity, t = kernels.legs(
            cx, cy, radii, self._px, self._py, self.ka, self.wavelength
        )
        if walls[0].shape[0]:
            start = np.broadcast_to(self.positions[:, None, :], (*dist.shape, 2))
            end = np.stack([cx, cy], axis=1)[None] - radii[None, :, None] * np.stack(
                [ux, uy], axis=-1
            )
            t = np.where(segments_cross(start, end, *walls), 0.0, t)
        return {"dist": dist, "ux": ux, "uy": uy, "directivity": directivity, "transmission": t}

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
        if self._specular:
            # Transmission per leg as before; directivity at the path's two specular points.
            t = geo["transmission"]
            amp *= t[:, None, :, None] * t[None, :, None, :]
            cx, cy = np.ascontiguousarray(centers[:, 0]), np.ascontiguousarray(centers[:, 1])
            amp *= kernels.second_order_directivity(cx, cy, radii, self._px, self._py, self.ka)
        else:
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
        out = np.zeros((self.n * self.n, r.n_samples))
        ch = np.arange(self.n * self.n)
        amp = (level * r.full_scale).ravel()
        delay = d.ravel() / self.c
        kernels.synthesize(out, ch, amp, delay, self.table, self._rate, self.oversample)
        return out.reshape(self.n, self.n, r.n_samples)


@lru_cache(maxsize=1)
def _normal_table() -> NDArray[np.float32]:
    """The two-level inverse-CDF table of :func:`~sonar_env.acoustics.kernels.unit_noise`.

    Row 0: N(0, 1) quantiles at the centres of 4096 equal-probability bins. Row 1: those
    of the lowest bin split into 4096 (probabilities (j + 0.5) / 2^24), down to -5.4 sigma.
    The noise's CDF is within half a bin (1.2e-4) of the Gaussian's in the body and within
    3e-8 in the refined tails; after the ADC rounds 3 LSB rms noise, the counts are about
    1e-3 from exact Gaussian noise's in total variation (a 65,536-bin table: 8e-5, but it
    stops at 4.3 sigma and does not fit in L1).
    """
    bins = kernels.NORMAL_BINS
    centre = (np.arange(bins) + 0.5) / bins
    table = ndtri(np.stack([centre, centre / bins])).astype(np.float32)
    table.setflags(write=False)
    return table


def capture_key(source: NoiseSource) -> int:
    """The noise key of a capture: drawn from a generator now, or one drawn before.

    A caller that must draw other numbers from the capture's generator after its key and
    before the capture is simulated (the batched v1 env starting the next episode in the
    step that ends one) draws the key with :func:`noise_key` and passes it instead; the
    capture is the same. ``None`` (noise-free) gives 0.
    """
    if source is None:
        return 0
    if isinstance(source, int):
        return source
    return noise_key(source)


def noise_key(rng: np.random.Generator) -> int:
    """One raw 64-bit draw of ``rng``: the key of a capture's noise stream.

    The simulator's noise is counter-based: flat sample ``k`` of a capture takes the 16
    bits ``k % 4`` of :func:`~sonar_env.acoustics.kernels.noise_word` of this key and
    ``k // 4`` (the top 12 pick its bin of the normal table), computed for the samples a
    capture produces and no others. Every capture given a generator takes
    one key (whether the rig is noisy or not), so ``rng`` advances by one output per
    capture whichever samples are kept.
    """
    return int(rng.bit_generator.random_raw())


def gaussian_noise(
    rng: np.random.Generator, shape: tuple[int, ...], sigma: float
) -> NDArray[np.float32]:
    """Gaussian noise as the simulator makes it: counter-based uniforms, inverse-CDF table.

    One key is drawn from ``rng`` (:func:`noise_key`); the value at flat index ``k`` is
    :func:`~sonar_env.acoustics.kernels.unit_noise` of it, a lookup in a two-level
    inverse-CDF table (4096 bins, the extreme two split again: Gaussian to 5.4 sigma).

    Args:
        rng: The source of the key.
        shape: Output shape.
        sigma: Standard deviation.

    Returns:
        float32 noise of the given shape.
    """
    noise = kernels.unit_noise_array(
        _normal_table(), np.uint64(noise_key(rng)), math.prod(shape)
    ).reshape(shape)
    noise *= np.float32(sigma)
    return noise


def receive_band_noise(
    rng: np.random.Generator, rig: Rig, n_channels: int, sigma: float | None = None
) -> NDArray[np.float32]:
    """Receive-band noise as the simulator makes it (``PhysicsModel(noise="band")``).

    One key is drawn from ``rng`` (:func:`noise_key`); each channel is unit white noise of
    that key's stream through the rig's receive resonance, sampled
    (:func:`~sonar_env.acoustics.pulse.receive_band_filter`, run as
    :func:`~sonar_env.acoustics.kernels.band_noise`). Its rms is ``sigma`` and its spectrum
    the sampled receive resonance's, peaking at ``rig.center_frequency_hz``.

    Args:
        rng: The source of the key.
        rig: The rig whose receive band shapes the noise (Q, f0, sample rate, samples).
        n_channels: Channels.
        sigma: rms, ADC counts; ``rig.noise_lsb`` by default.

    Returns:
        float32 noise, shape (n_channels, rig.n_samples).
    """
    if int(n_channels) != n_channels or n_channels < 1:
        raise ValueError(f"n_channels must be a positive integer, got {n_channels}")
    scale = rig.noise_lsb if sigma is None else float(sigma)
    band = receive_band_filter(rig) * np.array([scale, scale, 1.0, 1.0])
    size, n = int(n_channels) * rig.n_samples, rig.n_samples
    key = np.uint64(noise_key(rng))
    warmup = receive_band_warmup(rig)
    out = kernels.band_noise(size, n, key, _normal_table(), band, warmup, n)
    return out.reshape(int(n_channels), n)


@lru_cache(maxsize=8)
def _cached(
    rig: Rig, medium: Medium, walls: bool, second_order: bool, physics: PhysicsModel
) -> EchoSimulator:
    return EchoSimulator(rig, medium, walls=walls, second_order=second_order, physics=physics)


def echoes(
    scene: Scene,
    pose: Pose,
    rng: np.random.Generator | None = None,
    rig: Rig | None = None,
    medium: Medium | None = None,
    *,
    walls: bool = True,
    second_order: bool = False,
    physics: PhysicsModel | None = None,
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
        physics: The simulator's physics; the current model (``PhysicsModel()``) by default.

    Returns:
        Signed, quantised ADC counts (float64), shape (n_tx, n_rx, n_samples).
    """
    model = physics if physics is not None else PhysicsModel()
    sim = _cached(rig or Rig.paper(), medium or Medium(), walls, second_order, model)
    return sim.acquire(scene, pose, rng)


def occlusion(
    scene: Scene, pose: Pose, rig: Rig | None = None, medium: Medium | None = None
) -> Occlusion:
    """Shadowing labels of every pole in ``scene`` seen from ``pose`` (see :class:`Occlusion`)."""
    return occlusion_simulator(rig, medium).occlusion(scene, pose)


def occlusion_simulator(rig: Rig | None = None, medium: Medium | None = None) -> EchoSimulator:
    """The simulator whose transmissions label shadowing (walls on, first order); shared.

    Hold it to label many scenes: :meth:`EchoSimulator.shadowed` of it is what
    :func:`occlusion` reports as ``shadowed``. The labels come from the shadow
    transmissions alone, which are the same in every :class:`PhysicsModel`.
    """
    return _cached(rig or Rig.paper(), medium or Medium(), True, False, PhysicsModel())
