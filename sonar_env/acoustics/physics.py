"""Which approximations the simulator makes: where directivity is read, how noise is shaped.

Two choices (issue 15, "Simulator approximations"), one frozen option so that a published
result names the model it was made with:

- ``directivity``: a pole's echo leaves the transmitter toward, and reaches the receiver
  from, the *specular point* of the path, the point of the pole's surface where the
  reflection law holds (:func:`~sonar_env.acoustics.kernels.specular_point`), not the
  pole's centre. The two directions differ by up to ``a / r`` (1.2 deg for a 2.5 cm pole at
  60 cm); on the steep flank of a ka = 17 piston's main lobe that moves second-order
  paths, whose bounce between two poles can be far from monostatic, by 16% (median; 57% at
  the 90th percentile) over the paper's configurations, first-order ones by 0.75%
  (docs/physics.md). Walls are read at their image-source reflection point in both models
  (they always were).
- ``noise``: the analogue noise at the ADC input is white, or the output of the receive
  transducer's resonance (:func:`~sonar_env.acoustics.pulse.receive_band_filter`: the
  band-pass at ``f0`` with quality factor ``Q`` that every echo also passes through on
  receive). Both have ``Rig.noise_lsb`` as their rms in ADC counts, over the whole band
  to Nyquist: the band shape moves the same power into the echoes' band rather than adding
  any.

Ranges, delays, echo strengths and shadow transmissions are the same in both models
(shadowing labels do not depend on this option).

The current model reads directivity at the specular point and keeps the noise white; band
noise is the option ``PhysicsModel(noise="band")`` (``--physics band``). It changed no
complex-variant score of the paper table (docs/physics.md) and costs 1.7x per gated
capture (7.4 against 4.3 ms for 64 captures of the v1 range gate), which in an RL loop is
most of a step's simulation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

#: Where a pole path's transmit and receive directivity are read.
Directivity = Literal["centre", "specular"]
#: The spectrum of the analogue noise.
NoiseShape = Literal["white", "band"]


@dataclass(frozen=True)
class PhysicsModel:
    """The simulator's physics choices (issue 15); the default is the current model.

    ``PhysicsModel.legacy()`` is the model every result published before issue 15 was made
    with (SonarMapping-v0 keeps it, bit for bit, and so does ``sonar-env paper`` unless
    told ``--physics current``).

    Attributes:
        directivity: ``"specular"`` reads each path's piston directivity toward the
            specular point on the pole, for first- and second-order paths; ``"centre"``
            toward the pole's centre (the legacy approximation).
        noise: ``"white"`` leaves the analogue noise white (the default); ``"band"`` shapes
            it by the receive resonance (Q, f0 of the rig); ``Rig.noise_lsb`` rms either way.
    """

    directivity: Directivity = "specular"
    noise: NoiseShape = "white"

    def __post_init__(self) -> None:
        if self.directivity not in get_args(Directivity):
            raise ValueError(
                f"PhysicsModel.directivity must be one of {get_args(Directivity)}, "
                f"got {self.directivity!r}"
            )
        if self.noise not in get_args(NoiseShape):
            raise ValueError(
                f"PhysicsModel.noise must be one of {get_args(NoiseShape)}, got {self.noise!r}"
            )

    @classmethod
    def legacy(cls) -> PhysicsModel:
        """The model before issue 15: centre directivity, white noise."""
        return cls(directivity="centre", noise="white")

    @classmethod
    def named(cls, name: str) -> PhysicsModel:
        """The model called ``name``: ``"legacy"``, ``"current"`` or ``"band"``.

        Raises:
            ValueError: For any other name.
        """
        try:
            return PHYSICS_MODELS[name]
        except KeyError:
            raise ValueError(
                f"unknown physics model {name!r}: use one of {sorted(PHYSICS_MODELS)}"
            ) from None

    @property
    def name(self) -> str:
        """``"legacy"``, ``"current"``, ``"band"``, or ``"directivity=...,noise=..."``."""
        for key, model in PHYSICS_MODELS.items():
            if model == self:
                return key
        return f"directivity={self.directivity},noise={self.noise}"


#: The named models, as ``--physics`` takes them.
PHYSICS_MODELS: dict[str, PhysicsModel] = {
    "legacy": PhysicsModel(directivity="centre", noise="white"),
    "current": PhysicsModel(),
    "band": PhysicsModel(noise="band"),
}
