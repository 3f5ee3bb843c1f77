import math

import pytest

from sonar_env.acoustics import Medium, absorption_db_per_m, speed_of_sound


@pytest.mark.parametrize(
    ("f", "t", "rh", "expected"),
    [
        (50e3, 20, 50, 1.66),
        (50e3, 20, 30, 1.27),
        (50e3, 20, 70, 1.74),
        (50e3, 25, 50, 1.86),
        (50e3, 10, 50, 1.02),
        (40e3, 20, 50, 1.32),
        (60e3, 20, 50, 1.98),
    ],
)
def test_absorption_matches_iso_9613_values_of_the_brief(f, t, rh, expected):
    assert absorption_db_per_m(f, t, rh) == pytest.approx(expected, abs=0.01)


@pytest.mark.parametrize(("t", "rh", "expected"), [(20, 50, 343.99), (30, 50, 350.31)])
def test_speed_of_sound_cramer(t, rh, expected):
    assert speed_of_sound(t, rh) == pytest.approx(expected, abs=0.02)


def test_dry_speed_of_sound_close_to_ideal_gas():
    ideal = 331.3 * math.sqrt(1 + 20 / 273.15)
    assert ideal == pytest.approx(343.2, abs=0.02)
    # Cramer's real-gas and CO2 terms put it 0.16 m/s above the ideal-gas formula.
    assert speed_of_sound(20, 0) == pytest.approx(ideal, abs=0.2)


def test_medium_properties_and_stale_h_arithmetic():
    m = Medium()
    assert m.speed_of_sound == pytest.approx(343.99, abs=0.02)
    assert m.absorption_db_per_m(50e3) == pytest.approx(1.66, abs=0.01)
    # BRIEF: 1 C shifts a 1.2 m round trip by ~0.17%, ~1.2 samples at 200 kHz.
    shift = 1.2 / Medium(20).speed_of_sound - 1.2 / Medium(21).speed_of_sound
    assert shift * 200e3 == pytest.approx(1.2, abs=0.15)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"temperature_c": 100},
        {"relative_humidity": -1},
        {"relative_humidity": 120},
        {"pressure_kpa": 0},
    ],
)
def test_bad_medium_raises(kwargs):
    with pytest.raises(ValueError):
        Medium(**kwargs)
