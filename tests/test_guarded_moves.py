"""How the arm's guarded moves and its way out of the pile decide, with the physics stood in for.

`Execution._guarded_line` (a stop counts where the still arm still reads it) and
`Picking._rise_empty` (the empty cup straight up out of the pile before the arm turns away)
are decisions over what the arm's moves report; here the moves are scripted, so each case is
exactly the one named. tests/test_pick_place.py and tests/test_set_down.py run them under physics.
"""

from types import SimpleNamespace

import numpy as np

from cell.robot.execution import CONFIRM_S, MAX_UNCONFIRMED, _Monitor
from cell.robot.motion import TcpPose
from cell.robot.picking import Picking


class ScriptedArm(Picking):
    """`_line` and `_hold` scripted: each line runs to its end unless `stops_at` says where a
    guard stops it (a fraction of the way), each hold only passes time. `pushed(t)` is the
    guard's reading at time t."""

    def __init__(self, stops_at=(), pushed=lambda t: False, unreachable=()):
        self.data = SimpleNamespace(time=0.0)
        self.stopped_at = None
        self.stops_at, self.pushed, self.unreachable = list(stops_at), pushed, unreachable
        self.pos = np.zeros(3)
        self.lines: list[np.ndarray] = []
        self.speeds: list[float] = []
        self.transfer_z, self.empty_z = {"source": 1.4, "staging": 1.1}, 1.2
        self.config = SimpleNamespace(motion=SimpleNamespace(max_tcp_speed=1.0, approach_speed=0.1))
        self.payload = None  # the cup empty: guarded moves at the arm's own accelerations

    def _line(self, start, end, speed, monitor=None, stop=None, watch=None, accel=1.0):
        if any(abs(end.pos[2] - z) < 1e-9 for z in self.unreachable):
            return "unreachable"
        self.lines.append(end.pos.copy())
        self.speeds.append(speed)
        share = self.stops_at.pop(0) if stop is not None and self.stops_at else 1.0
        self.data.time += 0.1
        self.pos = start.pos + share * (end.pos - start.pos)
        if share < 1.0:
            self.stopped_at = self.data.time
        return None

    def _hold(self, seconds, monitor, watch=None):
        self.data.time += seconds

    def _current_pose(self):
        return TcpPose(self.pos.copy(), 0.0)

    def guard(self):
        return lambda: self.pushed(self.data.time)


def test_a_stop_the_still_arm_still_reads_ends_the_move_there():
    arm = ScriptedArm(stops_at=[0.5], pushed=lambda t: t >= 0.1)  # pressed from the stop on
    failure, stopped = arm._guarded_line(TcpPose(np.zeros(3), 0.0), TcpPose(np.array([0.0, 0.0, -1.0]), 0.0), 0.5,
                                         _Monitor(), arm.guard())
    assert (failure, stopped) == (None, True) and len(arm.lines) == 1
    np.testing.assert_allclose(arm.pos, [0.0, 0.0, -0.5])


def test_a_stop_that_fades_goes_on_down_slowly_and_a_move_that_ran_its_length_did_not_stop():
    passing = lambda t: 0.1 <= t < 0.1 + CONFIRM_S / 2  # noqa: E731  a push that is gone once the arm stands
    arm = ScriptedArm(stops_at=[0.3], pushed=passing)
    failure, stopped = arm._guarded_line(TcpPose(np.zeros(3), 0.0), TcpPose(np.array([0.0, 0.0, -1.0]), 0.0), 0.5,
                                         _Monitor(), arm.guard())
    assert (failure, stopped) == (None, False) and len(arm.lines) == 2  # on from where it stopped, to the end
    assert arm.speeds == [0.5, 0.1]  # at `approach_speed` once a stop faded
    np.testing.assert_allclose(arm.pos, [0.0, 0.0, -1.0])


def test_stops_that_keep_fading_count_after_the_last_try():
    arm = ScriptedArm(stops_at=[0.2] * (MAX_UNCONFIRMED + 1), pushed=lambda t: False)
    failure, stopped = arm._guarded_line(TcpPose(np.zeros(3), 0.0), TcpPose(np.array([0.0, 0.0, -1.0]), 0.0), 0.5,
                                         _Monitor(), arm.guard())
    assert (failure, stopped) == (None, True) and len(arm.lines) == MAX_UNCONFIRMED + 1
    assert arm.pos[2] > -1.0


def test_the_empty_cup_rises_to_the_transfer_height_else_to_its_own_and_never_turns_away_low():
    arm = ScriptedArm()
    arm.pos = np.array([0.1, 0.5, 0.85])  # in the nest
    assert arm._rise_empty(np.array([0.1, 0.5, 0.85]), 0.0, "source") is None
    np.testing.assert_allclose(arm.lines[-1], [0.1, 0.5, 1.4])
    high = ScriptedArm(unreachable=(1.4,))  # a box's transfer height over this heap is out of reach
    assert high._rise_empty(np.array([0.1, 0.5, 0.85]), 0.0, "source") is None
    np.testing.assert_allclose(high.lines[-1], [0.1, 0.5, 1.2])
    neither = ScriptedArm(unreachable=(1.4, 1.2))
    assert neither._rise_empty(np.array([0.1, 0.5, 0.85]), 0.0, "source") == "unreachable"
    shelf = ScriptedArm(unreachable=(1.1,))  # off the shelf there is no lower height to try
    assert shelf._rise_empty(np.array([0.1, 0.5, 0.85]), 0.0, "staging") == "unreachable" and not shelf.lines

