"""The acoustic simulator: air, rig, pulse, directivity, shadows and full-matrix echoes."""

from sonar_env.acoustics.directivity import piston_directivity
from sonar_env.acoustics.medium import Medium, absorption_db_per_m, speed_of_sound
from sonar_env.acoustics.physics import PHYSICS_MODELS, PhysicsModel
from sonar_env.acoustics.pulse import pulse_table, receive_band_filter, two_way_pulse
from sonar_env.acoustics.rig import Rig
from sonar_env.acoustics.shadowing import leg_transmission, strip_transmission
from sonar_env.acoustics.simulator import (
    SHADOW_THRESHOLD_DB,
    EchoSimulator,
    Occlusion,
    echoes,
    gaussian_noise,
    occlusion,
    occlusion_simulator,
    receive_band_noise,
)

__all__ = [
    "PHYSICS_MODELS",
    "SHADOW_THRESHOLD_DB",
    "EchoSimulator",
    "Medium",
    "Occlusion",
    "PhysicsModel",
    "Rig",
    "absorption_db_per_m",
    "echoes",
    "gaussian_noise",
    "leg_transmission",
    "occlusion",
    "occlusion_simulator",
    "piston_directivity",
    "pulse_table",
    "receive_band_filter",
    "receive_band_noise",
    "speed_of_sound",
    "strip_transmission",
    "two_way_pulse",
]
