"""Sensor and calibration noise: what separates a rendered frame from a real one.

Applied to every depth image (noise growing with distance, quantisation, missing
pixels at depth edges and stereo occlusions, random dropouts) and to poses (extrinsic
calibration offset per camera, pick-point error per pick). All draws come from a
seeded `numpy.random.Generator`, so the same seed and call order give the same frames.

The `nominal` profile is an Intel RealSense D415-class active-stereo camera at about
1 m, calibrated by a standard eye-to-hand procedure; `high` is a D435-class camera
(wider field of view, shorter baseline), a poor calibration and a slipping cup.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import cv2
import numpy as np
from numba import njit

from perception.camera import DepthFrame, Pose, valid_depth
from policy.errors import InputError


@dataclass(frozen=True)
class NoiseConfig:
    """Every noise parameter (all zero = a perfect sensor)."""

    # depth: sigma_z(z) = depth_sigma_base_m + depth_sigma_z2_per_m * z^2 (stereo RMS error)
    depth_sigma_base_m: float = 0.0
    depth_sigma_z2_per_m: float = 0.0
    depth_quantum_m: float = 0.0  # output depth unit; 0 = continuous
    missing_rate: float = 0.0  # random invalid pixels anywhere (poor texture, speckle)
    stereo_baseline_m: float = 0.0  # occlusion bands beside depth steps (second view blocked)
    edge_missing_prob: float = 0.0  # pixels near a depth step lost with this probability
    edge_jump_m: float = 0.01  # depth step that counts as an edge
    edge_width_px: int = 2  # how far from the step the loss reaches
    # poses
    extrinsic_trans_sigma_m: float = 0.0  # per-axis camera position error (per camera, fixed)
    extrinsic_rot_sigma_deg: float = 0.0  # per-axis camera rotation error (per camera, fixed)
    pick_xy_sigma_m: float = 0.0  # per-axis error of where the cup lands (per pick)
    pick_yaw_sigma_deg: float = 0.0  # yaw error of the cup on the box (per pick)

    def __post_init__(self) -> None:
        for f in fields(self):
            if getattr(self, f.name) < 0:
                raise InputError(f"noise parameter {f.name} must be >= 0, got {getattr(self, f.name)}")
        if self.missing_rate > 1 or self.edge_missing_prob > 1:
            raise InputError("noise probabilities must be <= 1")


NOMINAL = NoiseConfig(
    # Intel's stereo RMS model: sigma_z = z^2 * subpixel / (f_px * baseline) (Grunnet-Jepsen
    # et al., "Tuning depth cameras for best performance", Intel white paper, 2019).
    # D415: baseline 55 mm, 1280x720 depth with HFOV 65 deg -> f = 640 / tan(32.5 deg)
    # = 1005 px; subpixel 0.08 px (the paper's typical textured-scene value):
    # 0.08 / (1005 * 0.055) = 1.45e-3 / m, i.e. 1.0 mm at 0.85 m, 1.45 mm at 1 m.
    depth_sigma_z2_per_m=1.45e-3,
    depth_sigma_base_m=0.0,
    # D400 default depth unit (z16 stream, depth_units = 0.001 m).
    depth_quantum_m=0.001,
    # D415 fill rate is specified at >= 99 % on textured targets -> 1 % dropouts.
    missing_rate=0.01,
    # the D415's 55 mm baseline produces the stereo occlusion band beside every step.
    stereo_baseline_m=0.055,
    # cardboard edges: mixed pixels that the D400 confidence filter invalidates; half of
    # the pixels within 1 px of a step (engineering estimate, no datasheet value).
    edge_missing_prob=0.5,
    edge_jump_m=0.01,
    edge_width_px=1,
    # eye-to-hand checkerboard/ChArUco calibration: residuals around 1 mm and 0.1 deg are
    # typical (e.g. the MoveIt hand-eye calibration tutorial's reported errors); per axis.
    extrinsic_trans_sigma_m=0.001,
    extrinsic_rot_sigma_deg=0.1,
    # UR5e repeatability is +-0.03 mm (UR datasheet), negligible; the error is the suction
    # bellows settling on the face: about 1 mm and 0.5 deg (engineering estimate).
    pick_xy_sigma_m=0.001,
    pick_yaw_sigma_deg=0.5,
)

HIGH = NoiseConfig(
    # D435: baseline 50 mm, 848x480 depth with HFOV 87 deg -> f = 424 / tan(43.5 deg) =
    # 447 px; subpixel 0.1 px (less texture): 0.1 / (447 * 0.05) = 4.5e-3 / m (3.2 mm at
    # 0.85 m), plus a 0.5 mm floor for temperature drift.
    depth_sigma_z2_per_m=4.5e-3,
    depth_sigma_base_m=0.0005,
    # D400 default depth unit, as for nominal.
    depth_quantum_m=0.001,
    # 5 % dropouts: plain brown cardboard gives the D435's wider-angle, lower-resolution
    # imagers less texture than the D415's (engineering estimate: five times the nominal
    # 1 %, i.e. a 95 % fill rate, the low end of what Intel's tuning paper shows untuned).
    missing_rate=0.05,
    # the D435's 50 mm baseline (datasheet) sets the occlusion bands beside every step.
    stereo_baseline_m=0.05,
    # its global-shutter imagers at 848x480 see a cardboard edge across more pixels: mixed
    # pixels up to 2 px from a step, 80 % of them invalidated (engineering estimate).
    edge_missing_prob=0.8,
    edge_jump_m=0.01,
    edge_width_px=2,
    # a hurried calibration (few board poses, no refinement): three times the nominal
    # residuals, 3 mm and 0.3 deg per axis (engineering estimate).
    extrinsic_trans_sigma_m=0.003,
    extrinsic_rot_sigma_deg=0.3,
    # a worn cup whose bellows slide while the box is lifted: three times the nominal
    # 1 mm and 0.5 deg (engineering estimate).
    pick_xy_sigma_m=0.003,
    pick_yaw_sigma_deg=1.5,
)

PROFILES: dict[str, NoiseConfig] = {"none": NoiseConfig(), "nominal": NOMINAL, "high": HIGH}


def noise_profile(name: str, **overrides: float) -> NoiseConfig:
    """A named profile, optionally with some parameters replaced (from the cell config)."""
    if name not in PROFILES:
        raise InputError(f"unknown noise profile {name!r}; choose one of {', '.join(PROFILES)}")
    known = {f.name for f in fields(NoiseConfig)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise InputError(f"unknown noise parameter(s): {', '.join(unknown)}")
    return replace(PROFILES[name], **overrides)


def _edge_band(depth: np.ndarray, valid: np.ndarray, jump: float, width: int) -> np.ndarray:
    """Pixels within `width` px of a depth step larger than `jump` (or of a missing pixel);
    `valid`: `valid_depth(depth)`."""
    d = np.where(valid, depth, 0.0).astype(np.float32)
    k = np.ones((3, 3), np.uint8)
    step = (cv2.dilate(d, k) - cv2.erode(d, k)) > jump
    if width > 1:
        step = cv2.dilate(step.astype(np.uint8), np.ones((2 * width - 1, 2 * width - 1), np.uint8)) > 0
    return step


def _stereo_occlusion(depth: np.ndarray, valid: np.ndarray, f_px: float, baseline: float) -> np.ndarray:
    """Pixels the second imager cannot see. As on the D400 series, depth is given in the
    left imager and the right one sits `baseline` further along +x (rectified pair):
    a point lands at u - f B / z there, and is hidden when a nearer pixel to its right
    lands at or left of it, which leaves the invalid band on the left of near objects.
    `valid`: `valid_depth(depth)`."""
    shifted = (f_px * baseline / np.where(valid, depth, np.inf)).astype(np.float64)  # f B / z in float32, as numpy divides it
    np.subtract(np.arange(depth.shape[1], dtype=np.float64)[None, :], shifted, out=shifted)
    return _hidden_kernel(shifted, valid)


@njit(cache=True, nogil=True)
def _hidden_kernel(shifted, valid):  # pragma: no cover - compiled
    """The valid pixels some valid pixel to their right lands left of (by 0.5 px) in the
    second imager: one right-to-left pass per row keeping the running minimum (numpy's
    `minimum.accumulate` along a row took 2 ms a frame)."""
    h, w = shifted.shape
    blocked = np.zeros((h, w), dtype=np.bool_)
    for i in range(h):
        reach = np.inf
        for j in range(w - 1, -1, -1):
            blocked[i, j] = valid[i, j] and reach < shifted[i, j] - 0.5
            if valid[i, j] and shifted[i, j] < reach:
                reach = shifted[i, j]
    return blocked


@dataclass(frozen=True)
class SceneLoss:
    """What a sensor loses of one rendered depth image whatever the draw: the pixels with no
    depth or hidden from the second imager (`lost`), and the band along depth steps where a
    pixel goes missing by chance (`edge`). Found once for all the exposures of a render."""

    valid: np.ndarray
    lost: np.ndarray
    edge: np.ndarray | None


def scene_loss(depth: np.ndarray, f_px: float, cfg: NoiseConfig) -> SceneLoss:
    """`SceneLoss` of a rendered depth image (float32, missing pixels = 0)."""
    valid = valid_depth(depth)
    lost = ~valid
    if cfg.stereo_baseline_m > 0:
        lost |= _stereo_occlusion(depth, valid, f_px, cfg.stereo_baseline_m)
    edge = _edge_band(depth, valid, cfg.edge_jump_m, cfg.edge_width_px) if cfg.edge_missing_prob > 0 else None
    return SceneLoss(valid, lost, edge)


def noisy_depth(depth: np.ndarray, f_px: float, cfg: NoiseConfig, rng: np.random.Generator,
                loss: SceneLoss | None = None) -> np.ndarray:
    """A real sensor's version of a rendered depth image (missing pixels = 0); `loss`: its
    `scene_loss`, where already found."""
    depth = np.asarray(depth, dtype=np.float32)
    loss = scene_loss(depth, f_px, cfg) if loss is None else loss
    valid, lost = loss.valid, loss.lost.copy()
    if loss.edge is not None:
        lost |= loss.edge & (rng.random(depth.shape) < cfg.edge_missing_prob)
    if cfg.missing_rate > 0:
        lost |= rng.random(depth.shape) < cfg.missing_rate
    z = np.where(valid, depth, 0.0).astype(np.float64)
    if cfg.depth_sigma_base_m > 0 or (cfg.depth_sigma_z2_per_m > 0 and valid.any()):  # some sigma > 0
        sigma = z * cfg.depth_sigma_z2_per_m
        sigma *= z
        sigma += cfg.depth_sigma_base_m
        noise = rng.standard_normal(depth.shape)
        noise *= sigma
        z += noise
    if cfg.depth_quantum_m > 0:
        z /= cfg.depth_quantum_m
        np.round(z, out=z)
        z *= cfg.depth_quantum_m
    lost |= z <= 0
    out = z.astype(np.float32)
    out[lost] = 0.0
    return out


def rotation_from_vector(rotvec: np.ndarray) -> np.ndarray:
    R, _ = cv2.Rodrigues(np.asarray(rotvec, dtype=np.float64).reshape(3, 1))
    return R


def sample_calibration_error(cfg: NoiseConfig, rng: np.random.Generator) -> Pose:
    """An extrinsic calibration error: the believed camera pose is true_pose * error."""
    rot = np.deg2rad(cfg.extrinsic_rot_sigma_deg) * rng.standard_normal(3)
    return Pose(rotation_from_vector(rot), cfg.extrinsic_trans_sigma_m * rng.standard_normal(3))


@dataclass(frozen=True)
class PickError:
    """Where the cup really lands relative to the commanded pick (in the face's plane)."""

    dx: float
    dy: float
    dyaw: float  # rad


def sample_pick_error(cfg: NoiseConfig, rng: np.random.Generator) -> PickError:
    dx, dy = cfg.pick_xy_sigma_m * rng.standard_normal(2)
    return PickError(float(dx), float(dy), float(np.deg2rad(cfg.pick_yaw_sigma_deg) * rng.standard_normal()))


class SensorNoise:
    """Noise for one episode: one fixed calibration error per camera (drawn the first time
    the camera is seen) and fresh image noise on every frame."""

    def __init__(self, cfg: NoiseConfig, seed: int | np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self._calibration: dict[str, Pose] = {}
        self._scene: tuple[DepthFrame, SceneLoss] | None = None  # the last render and its loss (`frame`)

    def calibration(self, camera: str) -> Pose:
        if camera not in self._calibration:
            self._calibration[camera] = sample_calibration_error(self.cfg, self.rng)
        return self._calibration[camera]

    def frame(self, frame: DepthFrame) -> DepthFrame:
        """The frame as the system gets it: noisy depth, and the pose it believes in. The
        exposures of one render (the same `frame` again) share its `scene_loss`."""
        if self._scene is None or self._scene[0] is not frame:
            self._scene = (frame, scene_loss(np.asarray(frame.depth, dtype=np.float32), frame.intrinsics.fx, self.cfg))
        depth = noisy_depth(frame.depth, frame.intrinsics.fx, self.cfg, self.rng, self._scene[1])
        pose = frame.pose.compose(self.calibration(frame.name))
        return replace(frame, depth=depth, pose=pose)

    def pick(self) -> PickError:
        return sample_pick_error(self.cfg, self.rng)
