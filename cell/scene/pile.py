"""Drop the boxes into the source bin, a few at a time, and let physics settle them.

Part of building the scene (before the cell starts): boxes wait in a parking row on
the floor, each wave of `WAVE` boxes is put above the current pile top with a random
orientation, and physics (`mj_step`) does the rest. Boxes that bounce out of the bin, or
come to rest towering more than `pile.max_above_rim` over its rim (or with their centre over
it, `pile.max_centre_above_rim`), are dropped again, and after `MAX_REDROPS` set aside in
the parking row. The result depends only on the generator state.
"""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np

from cell.config import MAX_PILE_BOXES, CellConfig
from cell.scene.catalog import BoxSpec, Catalog, draw_pile

WAVE = 4
WAVE_TIME = 0.35  # s of physics per wave
REST_SPEED = 0.002  # m/s: the pile counts as settled below this
MAX_REDROPS = 3


def pile_boxes(rng: np.random.Generator, config: CellConfig, catalog: Catalog,
               contents: np.random.Generator | None = None) -> list[BoxSpec]:
    """The boxes of one source pile drawn from `catalog` as `config.pile` asks; `contents`
    draws how each box's mass and centre of mass stray from the catalog's (`pile.mass_spread`,
    `pile.com_spread`), None keeps them exactly the catalog's."""
    p = config.pile
    boxes = draw_pile(rng, catalog, p.min_boxes, p.fill_ratio, float(np.prod(config.bins.packing.inner_size)),
                      p.density, p.friction, MAX_PILE_BOXES)
    if contents is None:
        return boxes
    return [replace(b, mass=b.mass * float(contents.uniform(1 - p.mass_spread, 1 + p.mass_spread)),
                    com=tuple(float(v) for v in contents.uniform(-1, 1, 3) * p.com_spread * b.half_size))
            for b in boxes]


def box_top(model: mujoco.MjModel, data: mujoco.MjData, body: int, geom: int) -> float:
    """World height of the highest corner of box `geom` on `body`."""
    return float(data.xpos[body][2] + np.abs(data.xmat[body].reshape(3, 3)[2]) @ model.geom_size[geom])


def random_quat(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation (Shoemake)."""
    u1, u2, u3 = rng.random(3)
    a, b = np.sqrt(1 - u1), np.sqrt(u1)
    return np.array([a * np.sin(2 * np.pi * u2), a * np.cos(2 * np.pi * u2), b * np.sin(2 * np.pi * u3), b * np.cos(2 * np.pi * u3)])


class PileDropper:
    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, config: CellConfig, box_bodies: list[int]):
        self.model, self.data, self.config = model, data, config
        self.bodies = box_bodies
        self.qadr = [model.jnt_qposadr[model.body_jntadr[b]] for b in box_bodies]
        self.vadr = [model.jnt_dofadr[model.body_jntadr[b]] for b in box_bodies]
        self.radius = [float(np.linalg.norm(model.geom_size[model.body_geomadr[b]])) for b in box_bodies]
        src = config.bins.source
        self.center = np.array(src.center_xy)
        self.inner = np.array(src.inner_size)
        self.floor_z = config.bins.table_height + src.floor_thickness

    def _set_pose(self, i: int, pos: np.ndarray, quat: np.ndarray) -> None:
        a, v = self.qadr[i], self.vadr[i]
        self.data.qpos[a : a + 3], self.data.qpos[a + 3 : a + 7] = pos, quat
        self.data.qvel[v : v + 6] = 0.0

    def _parking(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Box i's place (position, quaternion) in the parking row on the floor, off the cell."""
        x = -self.config.physics.scene_half_width + 0.2 + 0.25 * (i % 8)
        y = -1.0 + 0.25 * (i // 8)
        return np.array([x, y, self.radius[i]]), np.array([1.0, 0, 0, 0])

    def _park(self) -> None:
        for i in range(len(self.radius)):
            self._set_pose(i, *self._parking(i))

    def _pile_top(self, dropped: list[int]) -> float:
        tops = [self.data.xpos[self.bodies[i]][2] + self.radius[i] for i in dropped if self.in_bin(i)]
        return max([self.floor_z, *tops])

    def in_bin(self, i: int) -> bool:
        p = self.data.xpos[self.bodies[i]]
        inside_xy = np.all(np.abs(p[:2] - self.center) < self.inner[:2] / 2)
        return bool(inside_xy and p[2] > self.floor_z - 0.01)

    def towers(self, i: int) -> bool:
        """Whether box i's top stands more than `pile.max_above_rim` over the bin's rim, or its
        centre more than `pile.max_centre_above_rim`."""
        rim, p = self.floor_z + self.inner[2], self.config.pile
        top = box_top(self.model, self.data, self.bodies[i], self.model.body_geomadr[self.bodies[i]])
        return top > rim + p.max_above_rim or self.data.xpos[self.bodies[i]][2] > rim + p.max_centre_above_rim

    def misplaced(self, dropped: list[int]) -> list[int]:
        """The dropped boxes the bin does not hold: out of it, or towering over its rim."""
        return [i for i in dropped if not self.in_bin(i) or self.towers(i)]

    def _drop_wave(self, wave: list[int], dropped: list[int], rng: np.random.Generator) -> None:
        # 2 x 2 cells over the bin, second row higher so neighbours never overlap at spawn
        z0 = self._pile_top(dropped) + self.config.pile.drop_gap
        for k, i in enumerate(wave):
            cell = np.array([(k % 2) - 0.5, (k // 2) - 0.5]) * self.inner[:2] / 2
            jitter = (rng.random(2) - 0.5) * 0.04
            z = z0 + self.radius[i] + (k // 2) * 0.3
            self._set_pose(i, np.r_[self.center + cell + jitter, z], random_quat(rng))
        mujoco.mj_forward(self.model, self.data)
        dropped.extend(wave)
        self._run(WAVE_TIME)

    def _run(self, seconds: float) -> None:
        steps = int(round(seconds / self.model.opt.timestep))
        mujoco.mj_step(self.model, self.data, nstep=steps)

    def max_speed(self) -> float:
        return max(float(np.linalg.norm(self.data.qvel[v : v + 3])) for v in self.vadr)

    def drop(self, rng: np.random.Generator) -> None:
        self._park()
        dropped: list[int] = []
        order = list(rng.permutation(len(self.bodies)))
        for start in range(0, len(order), WAVE):
            self._drop_wave(order[start : start + WAVE], dropped, rng)
        for _ in range(MAX_REDROPS):
            self.settle(self.config.pile.settle_time)
            out = self.misplaced(dropped)
            if not out:
                return
            for start in range(0, len(out), WAVE):
                self._drop_wave(out[start : start + WAVE], [i for i in dropped if i not in out], rng)
        self.settle(self.config.pile.settle_time)
        aside = self.misplaced(dropped)
        if aside:  # the bin is full: these wait for the next tote, in the parking row
            for i in aside:
                self._set_pose(i, *self._parking(i))
            mujoco.mj_forward(self.model, self.data)
            self.settle(self.config.pile.settle_time)

    def settle(self, max_seconds: float) -> None:
        chunk = 0.1
        for _ in range(int(np.ceil(max_seconds / chunk))):
            self._run(chunk)
            if self.max_speed() < REST_SPEED:
                return
