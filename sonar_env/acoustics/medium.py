"""The air the sound travels through: speed of sound and absorption from T, RH and pressure."""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Reference pressure of ISO 9613-1, kPa.
REFERENCE_PRESSURE_KPA = 101.325
#: CO2 mole fraction used by Cramer (1993), table of coefficients.
_CO2_MOLE_FRACTION = 0.000314
# Cramer (1993), JASA 93(5):2510, eq. (A1) coefficients a0..a15 (t in C, p in Pa).
_CRAMER = (
    331.5024,
    0.603055,
    -0.000528,
    51.471935,
    0.1495874,
    -0.000782,
    -1.82e-7,
    3.73e-8,
    -2.93e-10,
    -85.20931,
    -0.228525,
    5.91e-5,
    -2.835149,
    -2.15e-13,
    29.179762,
    0.000486,
)


@dataclass(frozen=True)
class Medium:
    """Still air, characterised by the three quantities its acoustics follow from.

    Attributes:
        temperature_c: Air temperature, degrees Celsius.
        relative_humidity: Relative humidity, percent (0-100).
        pressure_kpa: Static pressure, kPa.
    """

    temperature_c: float = 20.0
    relative_humidity: float = 50.0
    pressure_kpa: float = REFERENCE_PRESSURE_KPA

    def __post_init__(self) -> None:
        if not (math.isfinite(self.temperature_c) and -40.0 <= self.temperature_c <= 60.0):
            raise ValueError(
                f"Medium.temperature_c must lie in -40..60 C (ISO 9613-1's range), "
                f"got {self.temperature_c}"
            )
        if not (math.isfinite(self.relative_humidity) and 0.0 <= self.relative_humidity <= 100.0):
            raise ValueError(
                f"Medium.relative_humidity is a percentage in 0..100, got {self.relative_humidity}"
            )
        if not (math.isfinite(self.pressure_kpa) and 50.0 <= self.pressure_kpa <= 120.0):
            raise ValueError(
                f"Medium.pressure_kpa must be a plausible air pressure (50-120 kPa), "
                f"got {self.pressure_kpa}"
            )
        for name in ("temperature_c", "relative_humidity", "pressure_kpa"):
            object.__setattr__(self, name, float(getattr(self, name)))

    @property
    def speed_of_sound(self) -> float:
        """Speed of sound in m/s (Cramer 1993): 343.99 m/s at 20 C / 50% RH."""
        return speed_of_sound(self.temperature_c, self.relative_humidity, self.pressure_kpa)

    def absorption_db_per_m(self, frequency_hz: float) -> float:
        """Atmospheric absorption in dB/m at ``frequency_hz`` (ISO 9613-1)."""
        return absorption_db_per_m(
            frequency_hz, self.temperature_c, self.relative_humidity, self.pressure_kpa
        )

    def wavelength(self, frequency_hz: float) -> float:
        """Wavelength in metres at ``frequency_hz``."""
        return self.speed_of_sound / frequency_hz


def speed_of_sound(
    temperature_c: float,
    relative_humidity: float = 0.0,
    pressure_kpa: float = REFERENCE_PRESSURE_KPA,
) -> float:
    """Speed of sound in humid air, after Cramer (1993), JASA 93(5):2510.

    Gives 343.99 m/s at 20 C / 50% RH and 350.32 at 30 C / 50% RH (BRIEF section 5). In dry
    air at 20 C it gives 343.37 m/s, 0.16 m/s above the ideal-gas 331.3 sqrt(1 + T/273.15)
    = 343.21 m/s: Cramer includes CO2 and the real-gas terms.

    Args:
        temperature_c: Air temperature, C.
        relative_humidity: Relative humidity, percent.
        pressure_kpa: Static pressure, kPa.

    Returns:
        The speed of sound, m/s.
    """
    a = _CRAMER
    t = temperature_c
    p = pressure_kpa * 1e3
    kelvin = t + 273.15
    # Enhancement factor and saturation vapour pressure: Cramer (1993) appendix, after Giacomo.
    enhancement = 1.00062 + 3.14e-8 * p + 5.6e-7 * t * t
    p_sat = math.exp(
        1.2811805e-5 * kelvin**2 - 1.9509874e-2 * kelvin + 34.04926034 - 6.3536311e3 / kelvin
    )
    xw = relative_humidity / 100.0 * enhancement * p_sat / p
    xc = _CO2_MOLE_FRACTION
    return (
        a[0]
        + a[1] * t
        + a[2] * t * t
        + (a[3] + a[4] * t + a[5] * t * t) * xw
        + (a[6] + a[7] * t + a[8] * t * t) * p
        + (a[9] + a[10] * t + a[11] * t * t) * xc
        + a[12] * xw * xw
        + a[13] * p * p
        + a[14] * xc * xc
        + a[15] * xw * p * xc
    )


def absorption_db_per_m(
    frequency_hz: float,
    temperature_c: float,
    relative_humidity: float,
    pressure_kpa: float = REFERENCE_PRESSURE_KPA,
) -> float:
    """Pure-tone atmospheric absorption, ISO 9613-1:1993 equations (1)-(5).

    At 50 kHz: 1.66 dB/m at 20 C / 50% RH, 1.27 at 30% RH, 1.74 at 70% RH, 1.86 at 25 C,
    1.02 at 10 C; at 20 C / 50% RH 1.32 dB/m at 40 kHz and 1.98 at 60 kHz (BRIEF section 5).

    Args:
        frequency_hz: Frequency, Hz.
        temperature_c: Air temperature, C.
        relative_humidity: Relative humidity, percent.
        pressure_kpa: Static pressure, kPa.

    Returns:
        The absorption coefficient, dB per metre.
    """
    kelvin = temperature_c + 273.15
    t_ref, t_triple = 293.15, 273.16  # ISO 9613-1 reference and triple-point temperatures
    pa = pressure_kpa / REFERENCE_PRESSURE_KPA
    c_sat = -6.8346 * (t_triple / kelvin) ** 1.261 + 4.6151  # ISO 9613-1 annex B
    h = relative_humidity * 10.0**c_sat / pa  # molar concentration of water vapour, %
    f_ro = pa * (24.0 + 4.04e4 * h * (0.02 + h) / (0.391 + h))  # oxygen relaxation, eq. (3)
    tr = kelvin / t_ref
    f_rn = pa * tr**-0.5 * (9.0 + 280.0 * h * math.exp(-4.170 * (tr ** (-1.0 / 3.0) - 1.0)))  # (4)
    f2 = frequency_hz * frequency_hz
    return (
        8.686
        * f2
        * (
            1.84e-11 / pa * tr**0.5
            + tr**-2.5
            * (
                0.01275 * math.exp(-2239.1 / kelvin) / (f_ro + f2 / f_ro)
                + 0.1068 * math.exp(-3352.0 / kelvin) / (f_rn + f2 / f_rn)
            )
        )
    )
