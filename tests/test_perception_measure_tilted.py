"""A box hanging tilted on the cup at the station: reported, not mis-measured."""

import re
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import perception_scenes as ps  # noqa: E402
from perception.measure import MeasureConfig, measure_box  # noqa: E402
from perception.noise import SensorNoise, noise_profile  # noqa: E402
from tests.test_perception_measure import render_station  # noqa: E402

HALF = np.array([0.07, 0.05, 0.0475])


def tilted_station_scene(tilt_deg: float, axis_yaw: float):
    """The station scene with its box turned `tilt_deg` about a cup-plane axis at `axis_yaw`
    through the cup's centre (the seal's pivot), as a box sealed askew hangs."""
    scene = ps.station_scene(HALF, 0.3, (0.005, -0.004), tcp_yaw=0.4)
    axis = np.array([np.cos(axis_yaw), np.sin(axis_yaw), 0.0])
    t = np.radians(tilt_deg)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    turn_tcp = np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K  # Rodrigues, in the cup frame
    turn = scene.tcp.R @ turn_tcp @ scene.tcp.R.T
    center = scene.tcp.t + turn @ (scene.box.center - scene.tcp.t)
    R = turn @ ps.yaw_matrix(scene.box.yaw)
    geom = re.search(r'<geom name="box0"[^>]*/>', scene.xml).group(0)
    new = re.sub(r'pos="[^"]*"', f'pos="{" ".join(map(str, center))}"', geom)
    new = re.sub(r'quat="[^"]*"', f'quat="{" ".join(map(str, ps.mat_to_quat(R)))}"', new)
    return ps.StationScene(scene.xml.replace(geom, new), scene.box, scene.tcp)


@pytest.mark.parametrize("tilt_deg, axis_yaw, noise", [(20.0, 0.0, "none"), (8.0, 1.2, "nominal"), (35.0, -0.5, "nominal")])
def test_a_tilted_box_is_reported_tilted(tilt_deg, axis_yaw, noise):
    scene = tilted_station_scene(tilt_deg, axis_yaw)
    frame, center, R, size = render_station(scene)
    # the simulator's box really is tilted that much to the cup axis
    assert np.degrees(np.arccos(abs(R[2, 2]))) == pytest.approx(tilt_deg, abs=0.1)
    m = measure_box(SensorNoise(noise_profile(noise), 2).frame(frame), scene.tcp)
    assert not m.ok and "tilted" in m.reason, (m.reason, m.height)
    assert f"{tilt_deg:.0f} deg" in m.reason or abs(float(re.search(r"(\d+) deg", m.reason).group(1)) - tilt_deg) <= 2


@pytest.mark.parametrize("noise", ["none", "nominal"])
def test_a_box_hanging_nearly_level_is_still_measured(noise):
    scene = tilted_station_scene(1.0, 0.7)
    frame, center, R, size = render_station(scene)
    m = measure_box(SensorNoise(noise_profile(noise), 5).frame(frame), scene.tcp, MeasureConfig())
    assert m.ok, m.reason
    assert abs(m.length - 2 * size[0]) < 3e-3 and abs(m.width - 2 * size[1]) < 3e-3
    assert abs(m.height - center[2] - size[2]) < 4e-3  # the lowest part of the face, within a degree's sag
