"""The wrist force-torque sensor: what the robot feels, as a UR e-Series controller reads it.

MuJoCo's `force`/`torque` sensors at the flange site (assets/suction_tool.xml) give the true
wrench the arm exerts on the tool. The robot never sees that: it reads it with a bias
(the sensor's accuracy, until it is zeroed), a slow drift, white noise (its precision), a
first-order low-pass filter and a delay, clipped to the measuring range. Its controller
then takes out what it expects: the tool's weight and the payload it was told
(`cell.robot.payload`), both at the orientation the joint encoders give (the TCP site's). What is left is
the external wrench: a contact pushing on the cup, or a box pulling harder than told.

    sensor = WristSensor(model, data, names.wrist_sensors, tool_body, tcp_site, config, rng)
    sensor.step()                        # after every mj_step
    sensor.zero(payload)                 # zero_ftsensor(): standing still, nothing touching
    push = sensor.push(payload)          # N pressing the cup back towards the flange
    pull, moment = sensor.cup_load()     # what hangs on the cup: N along its axis, N m at it

Frames: the sensor's axes are the tool's (z along the tool, out of the cup), the flange at
its origin, the cup's face `cup_distance` along z.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import mujoco
import numpy as np

from cell.robot.payload import Payload
from policy.bounds import check_fields, within

NOISE_BLOCK = 4096  # physics steps of sensor noise drawn at once


@dataclass(frozen=True)
class ForceTorqueConfig:
    """`[robot.ft_sensor]`: the wrist sensor and the thresholds the guarded moves act on.

    Defaults: the UR5e's built-in sensor, Universal Robots, "UR5e technical specifications"
    (e-Series data sheet): force range 50 N, precision 3.5 N, accuracy 4.0 N; torque range
    10 N m, precision 0.2 N m, accuracy 0.3 N m. Precision is taken as 2 sigma of one reading
    at the controller's 500 Hz, accuracy as 2 sigma of the bias before zeroing. The data
    sheet gives no drift, filter or latency: those are estimates, named as such.
    """

    force_precision_n: float = within(3.5, "[0, 50]")
    torque_precision_nm: float = within(0.2, "[0, 10]")
    force_accuracy_n: float = within(4.0, "[0, 50]")
    torque_accuracy_nm: float = within(0.3, "[0, 10]")
    force_range_n: float = within(50.0, "(0, 10000]")  # readings clip here (per axis)
    torque_range_nm: float = within(10.0, "(0, 1000]")
    # estimate: a strain-gauge bias wanders of the order of 1 N over minutes; the cell
    # zeroes before every guarded move, so only seconds of it matter
    force_drift_n_per_sqrt_s: float = within(0.05, "[0, 10]")
    torque_drift_nm_per_sqrt_s: float = within(0.003, "[0, 1]")
    sample_hz: float = within(500.0, "[10, 100000]")  # UR e-Series: 500 Hz control and RTDE
    # estimate: the first-order filter a guarded move reads (UR's own is not published);
    # 20 Hz takes the 500 Hz noise from 1.75 N to about 0.6 N and lags ~8 ms
    cutoff_hz: float = within(20.0, "[0.1, 1000]")
    latency_s: float = within(0.004, "[0, 0.1]")  # estimate: two 500 Hz control periods from reading to acting
    # a guarded move stops when the external push on the cup passes this: above the filtered
    # noise (~0.6 N) and the tool's inertia at the start of a slow descent, times a margin
    touch_force_n: float = within(6.0, "(0, 1000]")
    # ... or when the sideways force passes this (a carried box pressed by a neighbour's side,
    # `Cell.place`): a box swaying on the cup reads up to 6 N sideways moving down at 0.1 m/s
    side_touch_force_n: float = within(15.0, "(0, 1000]")

    def __post_init__(self) -> None:
        check_fields(self, "robot.ft_sensor")

    def noise_sigma(self, dt: float) -> tuple[float, float]:
        """sigma (N, N m) of one reading per physics step of `dt` (the 500 Hz samples in it averaged)."""
        samples = max(1.0, self.sample_hz * dt)
        return self.force_precision_n / 2 / math.sqrt(samples), self.torque_precision_nm / 2 / math.sqrt(samples)


class WristSensor:
    """The wrist sensor's signal chain, stepped with the physics."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, sensors: tuple[str, str], tool_body: int,
                 tcp_site: int, config: ForceTorqueConfig, rng: np.random.Generator) -> None:
        self.model, self.data, self.config, self.rng = model, data, config, rng
        force, torque = (model.sensor(name).id for name in sensors)
        self.force_adr, self.torque_adr = int(model.sensor_adr[force]), int(model.sensor_adr[torque])
        self.tcp_site, self.dt = tcp_site, float(model.opt.timestep)
        # the arrays read every physics step, as views of `data`'s buffers (found once, not per step)
        self._true_adr = np.r_[self.force_adr: self.force_adr + 3, self.torque_adr: self.torque_adr + 3]
        self._sensordata, self._tcp_pos = data.sensordata, data.site_xpos[tcp_site]
        self._tcp_rot = data.site_xmat[tcp_site].reshape(3, 3)
        cup_distance = float(model.site_pos[tcp_site][2])  # the sensor sits at the tool body's origin
        # the tool is the cell's own hardware: its mass and centre of mass are known exactly
        self.tool = Payload(float(model.body_mass[tool_body]), model.body_ipos[tool_body].copy() - [0, 0, cup_distance])
        self.cup = np.array([0.0, 0.0, cup_distance])  # flange -> cup face, sensor frame
        sf, st = config.noise_sigma(self.dt)
        self.sigma = np.array([sf] * 3 + [st] * 3)
        self.drift_step = np.array([config.force_drift_n_per_sqrt_s] * 3 + [config.torque_drift_nm_per_sqrt_s] * 3) * math.sqrt(self.dt)
        self.range = np.array([config.force_range_n] * 3 + [config.torque_range_nm] * 3)
        self._neg_range = -self.range
        self.bias = rng.normal(0.0, 1.0, 6) * np.array([config.force_accuracy_n / 2] * 3 + [config.torque_accuracy_nm / 2] * 3)
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * config.cutoff_hz * self.dt)
        self._dt2 = self.dt ** 2
        # the TCP's last two positions (forward kinematics of the joint encoders): its
        # acceleration, filtered and delayed as the wrench is, takes the tool's and the
        # payload's inertia out of the reading (a descent's first 20 ms read 5 N of push)
        self.tcp_track = [self._tcp_pos.copy(), self._tcp_pos.copy()]
        self.filtered = np.concatenate([self._raw(np.zeros(6)), np.zeros(3)])  # wrench (6), TCP acceleration (3)
        delay = int(round(config.latency_s / self.dt))
        self.delayed: deque[np.ndarray] = deque([self.filtered.copy()] * (delay + 1), maxlen=delay + 1)
        self.offset = np.zeros(6)  # what zero() took out
        self.saturated = False  # the last reading clipped on some axis (the robot sees that it did)
        self._noise, self._drift, self._next = np.zeros((0, 6)), np.zeros((0, 6)), 0
        self._signal = np.zeros(9)  # this step's clipped wrench and TCP acceleration, before the filter
        self._lever_tool = self.cup + self.tool.com  # flange -> the tool's centre of mass

    def _raw(self, noise: np.ndarray) -> np.ndarray:
        return self._sensordata[self._true_adr] + self.bias + noise

    def _draw_block(self) -> None:
        """The next `NOISE_BLOCK` steps' white noise and drift increments, scaled at once."""
        draw, self._next = self.rng.normal(0.0, 1.0, (NOISE_BLOCK, 12)), 0
        self._noise, self._drift = draw[:, :6] * self.sigma, draw[:, 6:] * self.drift_step

    def step(self) -> None:
        """One physics step of the signal chain: drift, noise, range, filter, delay."""
        if self._next >= len(self._noise):
            self._draw_block()
        k = self._next
        self._next += 1
        self.bias += self._drift[k]
        raw = self._raw(self._noise[k])
        signal = self._signal
        clipped = np.minimum(np.maximum(raw, self._neg_range), self.range)
        self.saturated = bool((clipped != raw).any())
        pos = self._tcp_pos.copy()
        before, last = self.tcp_track
        signal[:6] = clipped
        signal[6:] = (pos - 2.0 * last + before) / self._dt2
        self.tcp_track = [last, pos]
        signal -= self.filtered
        signal *= self.alpha
        self.filtered += signal
        self.delayed.append(self.filtered.copy())

    def reading(self) -> np.ndarray:
        """The wrench the controller has now (force N, torque N m about the flange), zeroed."""
        return self.delayed[0][:6] - self.offset

    def zero(self, payload: Payload | None) -> None:
        """Zero the sensor (URScript zero_ftsensor()): standing still with nothing touching, the
        reading becomes what the tool and `payload` weigh at this orientation."""
        self.offset = self.delayed[0][:6] - self._expected(payload)

    def external(self, payload: Payload | None) -> tuple[np.ndarray, np.ndarray]:
        """(force, moment about the cup face) applied to the tool by anything but the weight of
        the tool and `payload`: contacts, and whatever the told payload got wrong. Sensor frame."""
        wrench = self.reading() - self._expected(payload)
        force = -wrench[:3]  # the arm's wrench on the tool balances what acts on it
        moment = -wrench[3:] - _cross(self.cup, force)
        return force, moment

    def external_force(self, payload: Payload | None) -> np.ndarray:
        """`external`'s force alone, the same bits: what the guarded moves read every physics step."""
        return -(self.delayed[0][:3] - self.offset[:3] - self._expected_force(self._weights(payload)))

    def push(self, payload: Payload | None) -> float:
        """N pressing the cup back towards the flange (a contact below it), beyond `payload`'s weight."""
        return float(-self.external_force(payload)[2])

    def side_force(self, payload: Payload | None) -> float:
        """N of external force across the cup's axis, beyond `payload`'s weight and inertia."""
        force = self.external_force(payload)
        return math.hypot(force[0], force[1])

    def away_from_contact(self, payload: Payload | None, below: float) -> np.ndarray:
        """World xy unit vector pointing away from a contact felt now, `below` m under the cup
        (world z, e.g. the held box's bottom): along the sideways force where it is most of the
        force (a side pressed by a neighbour), else away from the contact point the moment about
        the cup puts in that plane (a corner come down on an edge; with m = r x f and r_z known,
        r_x = (r_z f_x - m_y) / f_z, r_y = (m_x + r_z f_y) / f_z); zero where nothing tells a side."""
        force, moment = self.external(payload)
        rot = self.data.site_xmat[self.tcp_site].reshape(3, 3)  # the tool's axes, from the joint encoders
        f, m = rot @ force, rot @ moment
        rz = -abs(below)
        if math.hypot(f[0], f[1]) > 0.5 * abs(f[2]):
            away = f[:2]
        elif abs(f[2]) > 1e-6:
            away = -np.array([rz * f[0] - m[1], m[0] + rz * f[1]]) / f[2]
        else:
            away = np.zeros(2)
        norm = float(np.linalg.norm(away))
        return away / norm if norm > 1e-9 else np.zeros(2)

    def cup_load(self) -> tuple[float, float]:
        """What hangs on the cup, all of it (the held box's weight included): pull N along the
        cup axis, moment N m at the cup face; as `Suction.hold_load` is the truth of."""
        force, moment = self.external(None)
        return float(force[2]), norm3(moment)

    def _weights(self, payload: Payload | None) -> list[tuple[np.ndarray, np.ndarray]]:
        """(lever from the flange, weight and inertia in the sensor frame) of the tool and of
        `payload` (the TCP's acceleration as the encoders give it, as late as the reading)."""
        gravity = self._tcp_rot.T @ (self.model.opt.gravity - self.delayed[0][6:])  # m/s^2 in the sensor frame
        weights = [(self._lever_tool, self.tool.mass * gravity)] if self.tool.mass > 0 else []
        if payload is not None and payload.mass > 0:
            weights.append((self.cup + payload.com, payload.mass * gravity))
        return weights

    @staticmethod
    def _expected_force(weights: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
        """The force part of `_expected`."""
        force = np.zeros(3)
        for _, weight in weights:
            force -= weight
        return force

    def _expected(self, payload: Payload | None) -> np.ndarray:
        """The arm's wrench on the tool against the weight and the inertia of the tool and `payload`."""
        weights = self._weights(payload)
        torque = np.zeros(3)
        for lever, weight in weights:
            torque -= _cross(lever, weight)
        return np.concatenate([self._expected_force(weights), torque])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of two 3-vectors, the same bits as `np.cross` at a tenth of its cost (it runs
    twice a physics step), on floats: numpy's scalars cost more than the products."""
    (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def norm3(v: np.ndarray) -> float:
    """`np.linalg.norm` of a 3-vector, the same bits (its dot product sums in order) without its overhead."""
    a, b, c = v.tolist()
    return math.sqrt(a * a + b * b + c * c)
