"""The station's check on the empty cup (perception.station_check) against the simulator's
true in-hand pose: under a poor calibration the measured offset is millimetres off; with the
error the check saw taken out, it is within a millimetre."""

from __future__ import annotations

import numpy as np
import pytest

from cell.config import CellConfig
from cell.episode import Episode
from cell.episode_config import EpisodeConfig
from perception.station_check import StationCorrection


@pytest.fixture(scope="module")
def checked_episode():
    ep = Episode(CellConfig(), EpisodeConfig(seed=2, noise="high"))
    ep.check_station()
    return ep


def test_the_check_sees_the_calibration_error_and_takes_it_out(checked_episode):
    ep = checked_episode
    assert ep.station is not None and set(ep.station_check) == {"shift_mm", "tilt_mm_per_m"}
    box, m, why = ep.pick_and_measure()
    assert box is not None, why
    true = ep.cell.true_grasp().offset
    # the error at the face's distance: the corrected height is the true one, so the distance is too
    error = ep.station.at(ep.station_tcp[2] - true[2] - ep.cell_config.cameras.station.pos[2])
    assert np.linalg.norm(m.offset + error[:2] - true[:2]) > 0.002  # the high profile's calibration moves it mm
    assert np.linalg.norm(m.offset - true[:2]) < 0.001
    assert abs(m.height - true[2]) < 0.001


def test_two_looks_separate_the_shift_from_the_tilt():
    truth = StationCorrection(np.array([0.002, -0.001, 0.003]), np.array([0.004, 0.006, 0.0]))
    looks = [(d, truth.at(d)) for d in (0.40, 0.56)]
    fitted = StationCorrection.from_looks(*looks)
    np.testing.assert_allclose(fitted.shift, truth.shift, atol=1e-12)
    np.testing.assert_allclose(fitted.at(0.47), truth.at(0.47), atol=1e-12)


def test_a_perfect_calibration_shows_no_error():
    ep = Episode(CellConfig(), EpisodeConfig(seed=0, noise="none"))
    ep.check_station()
    assert np.all(np.abs(ep.station.at(0.45)) < 3e-4)  # the lip's pixels alone: a fraction of a millimetre
