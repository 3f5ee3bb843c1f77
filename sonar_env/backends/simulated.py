"""The simulator as an acquisition backend: the same interface as the board."""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from sonar_env.acoustics.medium import Medium
from sonar_env.acoustics.physics import PhysicsModel
from sonar_env.acoustics.rig import Rig
from sonar_env.acoustics.simulator import EchoSimulator
from sonar_env.backends.base import Acquisition, AcquisitionBackend
from sonar_env.geometry import Pose
from sonar_env.scene import Scene


class SimulatedBackend(AcquisitionBackend):
    """Full-matrix captures from :class:`EchoSimulator` of a settable scene.

    ``physics`` is the simulator's (:class:`~sonar_env.acoustics.physics.PhysicsModel`):
    the current model by default; ``PhysicsModel.legacy()`` gives the captures of before
    issue 15 (SonarMapping-v0 passes it).

    Attributes:
        scene: The obstacles (world coordinates); set it to move them between captures.
        rig: The simulated bar.
        medium: The simulated air.
        simulator: The echo simulator doing the work.
    """

    nondeterministic = False

    def __init__(
        self,
        scene: Scene | None = None,
        rig: Rig | None = None,
        medium: Medium | None = None,
        *,
        walls: bool = True,
        second_order: bool = False,
        physics: PhysicsModel | None = None,
    ) -> None:
        self.scene = scene if scene is not None else Scene()
        self.rig = rig if rig is not None else Rig.paper()
        self.medium = medium if medium is not None else Medium()
        self.simulator = EchoSimulator(
            self.rig, self.medium, walls=walls, second_order=second_order, physics=physics
        )
        self.n_tx = self.rig.n_tx
        self.n_rx = self.rig.n_rx
        self.n_samples = self.rig.n_samples
        self.sample_rate = self.rig.sample_rate
        self._sequence = 0

    def acquire(self, pose: Pose, rng: np.random.Generator | None = None) -> Acquisition:
        """Simulate one capture of :attr:`scene` from ``pose`` (noise-free when ``rng`` is None)."""
        echoes = self.simulator.acquire(self.scene, pose, rng)
        self._sequence += 1
        return Acquisition(
            echoes=echoes,
            sample_rate=self.sample_rate,
            pose=pose,
            temperature_c=self.medium.temperature_c,
            timestamp=time.time(),
            meta={"backend": "simulated", "sequence": self._sequence},
        )

    def acquire_samples(
        self, pose: Pose, samples: NDArray[np.int64], rng: np.random.Generator | None = None
    ) -> NDArray[np.float64]:
        """The picked samples of a capture, bit for bit those of :meth:`acquire`.

        The echoes are synthesised whole (cheap); noise (counter-based: see
        :func:`~sonar_env.acoustics.simulator.noise_key`), rounding and clipping run on the
        picked samples only, and ``rng`` advances as for a whole capture (one draw). A subclass that
        overrides :meth:`acquire` (a fault model, say) gets the interface's default, which
        goes through its :meth:`acquire`.
        """
        if type(self).acquire is not SimulatedBackend.acquire:
            return super().acquire_samples(pose, samples, rng)
        self._sequence += 1
        return self.simulator.acquire_batch([self.scene], [pose], [rng], samples)[0]
