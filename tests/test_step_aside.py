"""Stepping aside for the next look at the pile (`motion.step_aside`): after a failed pick the
empty arm turns its base only as far as takes it out of the source camera's view of the bin
(its own model rendered at the joint angles it would take, `EpisodeSensing.source_clear`), not
all the way to the station. Judged on the robot rendered alone at the camera's full
resolution, where it stands after the move: no pixel of it over the bin nor beside its walls,
where the look reads a box perched on one (the arm read so raised e-commerce transfers out of
reach)."""

import dataclasses

import numpy as np
import pytest

import cell.episode as episode
from cell.cameras import camera_id, camera_intrinsics, camera_pose
from cell.commands.episode_args import compose_cell_config
from cell.episode_config import EpisodeConfig
from cell.robot.motion import TcpPose
from cell.scene.bins import rim_z, source_interior
from perception.camera import region_mask


@pytest.fixture(scope="module", params=[(None, None), ("paper", None), (None, "ecommerce")],
                ids=["default", "paper", "ecommerce"])
def ep(request):
    cell, catalog = request.param
    ep = episode.Episode(compose_cell_config(cell, catalog=catalog), EpisodeConfig(seed=0, policy="bestfit", noise="none"))
    yield ep
    ep.cameras.close()


def _arm_pixels_over_the_bin(ep) -> int:
    """Pixels of the source camera's full frame where the robot, rendered alone where it stands,
    covers what a look at the pile reads: the bin and `pile_reach` around it (a box perched on a
    wall), from the floor to the rim."""
    cfg, cell = ep.cell_config, ep.cell
    c = cfg.cameras.source
    own = ep.cameras.silhouette(cell.data, "source", c.width, c.height, cell.robot_geoms)
    lo, hi = source_interior(cfg)
    lo, hi = lo - ep.pile_reach(), hi + ep.pile_reach()
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (cfg.bins.table_height, rim_z(cfg, "source"))])
    cam = camera_id(cell.model, "source")
    bin_seen = region_mask(corners, camera_intrinsics(cell.model, cam, c.width, c.height), camera_pose(cell.data, cam))
    return int(np.count_nonzero(own & bin_seen))


def _over_the_pile(ep, at) -> float:
    """The empty cup to the source bin's transfer height over `at` (fractions of its interior
    along x and y); the base joint's angle there."""
    lo, hi = source_interior(ep.cell_config)
    xy = lo + np.asarray(at) * (hi - lo)
    assert ep.cell._transfer(TcpPose(np.array([*xy, ep.cell.transfer_z["source"]]), 0.0), "source") is None
    return float(ep.cell.q_ref[0])


@pytest.mark.parametrize("at", [(0.5, 0.5), (0.8, 0.75), (0.2, 0.25)])
def test_the_arm_turns_out_of_the_source_view_short_of_the_station(ep, at):
    """Over the bin's middle the arm is in the view, and turns out of it; high over its edge (a
    large catalog's transfer height) it may be out of the narrow view already, and stays."""
    before = _over_the_pile(ep, at)
    seen = _arm_pixels_over_the_bin(ep)
    to_station = ep.cell._turn_out(np.array(ep.cell_config.cameras.station.pos[:2]))
    ep.cell.step_aside(ep.source_clear)
    assert _arm_pixels_over_the_bin(ep) == 0
    turned = ep.cell.q_ref[0] - before
    if at == (0.5, 0.5):
        assert seen > 1000
    if seen:
        assert np.sign(turned) == np.sign(to_station) and abs(turned) < abs(to_station) - np.radians(10)
    else:
        assert turned == 0.0


def test_where_no_turn_clears_the_view_the_arm_parks_over_the_station(ep):
    _over_the_pile(ep, (0.5, 0.5))
    ep.cell.step_aside(lambda q: False)
    station = np.array(ep.cell_config.cameras.station.pos[:2])
    assert np.linalg.norm(ep.cell.tcp_pose()[0][:2] - station) < 0.01
    assert _arm_pixels_over_the_bin(ep) == 0


@pytest.mark.parametrize("step_aside", [False, True])
def test_the_episode_steps_aside_only_where_its_motion_config_says(ep, step_aside):
    _over_the_pile(ep, (0.5, 0.5))
    config = ep.cell_config
    ep.cell_config = dataclasses.replace(config, motion=dataclasses.replace(config.motion, step_aside=step_aside))
    try:
        ep.clear_the_view()
    finally:
        ep.cell_config = config
    station = np.array(config.cameras.station.pos[:2])
    assert (np.linalg.norm(ep.cell.tcp_pose()[0][:2] - station) > 0.05) == step_aside
    assert _arm_pixels_over_the_bin(ep) == 0
