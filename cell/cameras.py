"""Depth (and RGB) frames from named MuJoCo cameras, as plain `perception.camera` arrays.

MuJoCo cameras look along their -z axis with +y up; perception uses the RGB-D driver
convention (z forward, y down), so the pose is flipped here once:
R_cv = cam_xmat @ diag(1, -1, -1). Depth from `mujoco.Renderer` is already metric
along the optical axis; pixels where nothing was hit (at the far clip plane) are
reported missing (0), as a real sensor reports out-of-range pixels.
"""

from __future__ import annotations

import contextlib
from typing import Iterator

import cv2
import mujoco
import numpy as np

from perception.camera import DepthFrame, Intrinsics, Pose
from policy.errors import InputError

_GL_TO_CV = np.diag([1.0, -1.0, -1.0])
HIDDEN_GROUP = 5  # the geom group every other geom goes to while the self-filter renders (not drawn)


def camera_id(model: mujoco.MjModel, name: str) -> int:
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if cam < 0:
        raise InputError(f"no camera named {name!r} in the scene")
    return cam


def camera_intrinsics(model: mujoco.MjModel, cam: int, width: int, height: int) -> Intrinsics:
    """Intrinsics of a fovy camera rendered at width x height (f = (h/2) / tan(fovy/2))."""
    if np.any(model.cam_sensorsize[cam] > 0):
        raise InputError("cameras with sensorsize/focal are not supported; give the camera a fovy")
    return Intrinsics.from_fovy(float(model.cam_fovy[cam]), width, height)


def camera_pose(data: mujoco.MjData, cam: int) -> Pose:
    """Camera -> world in the z-forward, y-down convention."""
    return Pose(data.cam_xmat[cam].reshape(3, 3) @ _GL_TO_CV, data.cam_xpos[cam].copy())


def _single_sample_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """A renderer without the model's multisampling (`offsamples`, read once, here): it smooths
    colour edges only, and the depth and segmentation the cameras read come out the same bits
    without it (every render of seeds 0 to 2 and the paper cell's seed 2 compared), a quarter
    faster in llvmpipe."""
    quality = model.vis.quality
    samples, quality.offsamples = quality.offsamples, 0
    try:
        return mujoco.Renderer(model, height=height, width=width)
    finally:
        quality.offsamples = samples


class CameraRenderer:
    """Renders frames from one model; keeps one `mujoco.Renderer` per image size."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._option = mujoco.MjvOption()
        self._option.sitegroup[:] = 0  # sites are markers, not surfaces a sensor sees
        self._far = float(model.vis.map.zfar * model.stat.extent)

    def _check_size(self, width: int, height: int) -> None:
        g = self.model.vis.global_
        if width > g.offwidth or height > g.offheight:
            raise InputError(
                f"camera image {width}x{height} exceeds the offscreen buffer "
                f"{g.offwidth}x{g.offheight}; raise <visual><global offwidth offheight>"
            )

    def _renderer(self, width: int, height: int) -> mujoco.Renderer:
        key = (width, height)
        if key not in self._renderers:
            self._check_size(width, height)
            self._renderers[key] = _single_sample_renderer(self.model, width, height)
        return self._renderers[key]

    @contextlib.contextmanager
    def _alone(self, geoms: np.ndarray) -> Iterator[None]:
        """Only `geoms` drawn while in it: every other geom goes to a group the option does not
        show (geom groups are drawing only; nothing steps the physics meanwhile). The scene's
        own renderer then draws the self-filter's views: a renderer of a model copy cost 0.2 s
        of set-up per episode and geom set."""
        groups = self.model.geom_group.copy()
        others = np.ones(self.model.ngeom, dtype=bool)
        others[np.asarray(geoms, dtype=int).ravel()] = False
        self.model.geom_group[others] = HIDDEN_GROUP
        try:
            yield
        finally:
            self.model.geom_group[:] = groups

    def render(
        self, data: mujoco.MjData, camera: str, width: int, height: int, rgb: bool = False
    ) -> DepthFrame:
        """Depth frame (metres, 0 where nothing was hit) of `camera` in the current state."""
        cam = camera_id(self.model, camera)
        r = self._renderer(width, height)
        r.update_scene(data, camera=cam, scene_option=self._option)
        r.enable_depth_rendering()
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        depth[depth >= 0.999 * self._far] = 0.0
        color = None
        if rgb:
            color = r.render().copy()
        return DepthFrame(
            depth=depth,
            intrinsics=camera_intrinsics(self.model, cam, width, height),
            pose=camera_pose(data, cam),
            rgb=color,
            name=camera,
        )

    def silhouette(self, data: mujoco.MjData, camera: str, width: int, height: int, geoms: np.ndarray,
                   pad_px: int = 0) -> np.ndarray:
        """(height, width) bool: the pixels `geoms` cover in `camera`'s view, rendered alone at the
        pose `data` gives them, widened by `pad_px`. The robot's self-filter: it renders its own
        model at its joint angles and knows nothing of the rest of the scene, so the mask is
        where its model projects whether or not something stands between it and the camera
        (what the robot hides stays unseen, and so do the pixels of whatever lies in front of
        it there); a self-filter pads its model, as the silhouette's edge pixels mix it with
        what is behind."""
        r = self._renderer(width, height)
        with self._alone(geoms):
            r.update_scene(data, camera=camera_id(self.model, camera), scene_option=self._option)
        r.enable_segmentation_rendering()
        seg = r.render()
        r.disable_segmentation_rendering()
        own = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)  # only its geoms are drawn; the rest is background (-1)
        if not pad_px:
            return own
        return cv2.dilate(own.astype(np.uint8), np.ones((2 * pad_px + 1, 2 * pad_px + 1), np.uint8)).astype(bool)

    def own_depth(self, data: mujoco.MjData, camera: str, width: int, height: int, geoms: np.ndarray) -> np.ndarray:
        """(height, width) float32: the depth `geoms` alone show in `camera`'s view at the pose
        `data` gives them (0 where they are not): the robot's model rendered at its joints, the
        depth its own surfaces would be seen at where nothing stands in front of them."""
        r = self._renderer(width, height)
        with self._alone(geoms):
            r.update_scene(data, camera=camera_id(self.model, camera), scene_option=self._option)
        r.enable_depth_rendering()
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        depth[depth >= 0.999 * self._far] = 0.0
        return depth

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()
