"""The simulated device: a (mismatched) end-effector, its pneumatics and its camera.

:class:`SimulatedDevice` is what a closed-loop controller meets instead of a
real catheter. It is driven like one: set-points go to the pressure
back-end, time advances, and the camera delivers images. It knows its own
parameters (usually a :func:`~softcath.sim.mismatch.draw_mismatch` of the
design); the controller is given only the nominal design.

* **Mechanics**: the pose at the muscles' *true* line pressures (not the
  transducer readings), from the backbone model named by ``model``
  (:mod:`softcath.kinematics.models`: ``"paper"``, the paper's section-4
  scheme, or ``"rod"``, the Cosserat rod with guided tendons), so the device
  can run on a different mechanics than the controller's model. The tip follows the
  pressure without mechanical dynamics of its own: the catheter is light and
  over-damped next to the pneumatics' 50 ms (an assumption; no figure of the
  paper gives the end-effector's own response).
* **Pneumatics**: ``"plant"`` is :class:`softcath.hardware.simavr.SimavrBackend`
  in lockstep, the real firmware's pressure controller on the valve and line
  model of :mod:`softcath.hardware.plant` (needs ``make -C firmware``);
  ``"lag"`` is :class:`softcath.hardware.first_order.FirstOrderBackend` (tau 50 ms)
  on the simulated clock, for quick runs.
* **Camera**: ``"endoscope"`` is one camera on the axis at the base looking
  along +z (:func:`endoscope_camera`), the paper's "front view" in which its
  inverse kinematics is posed (section 5.1). It looks out along the hollow
  axis, so it sees the tip mark and not the tube's inside wall (the renderer
  draws the mark only). ``"stereo"`` is the bench pair of
  :func:`softcath.vision.synthetic_rig` at 640x480, with the tube. Images are
  rendered (:func:`softcath.vision.render_view`), blurred and noisy
  (:func:`softcath.vision.render.degrade`) and delivered ``latency_frames``
  frames after they were exposed, at ``fps`` frames a second.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..design import EndEffectorDesign
from ..errors import InputError, check_choice, check_range

__all__ = ["SimulatedDevice", "DeviceFrame", "endoscope_camera", "stereo_cameras",
           "PNEUMATICS", "CAMERAS", "device_pose_fn"]

PNEUMATICS = ("plant", "lag")
CAMERAS = ("endoscope", "stereo")

def _device_models() -> tuple[str, ...]:
    from ..kinematics.models import BACKBONE_MODELS

    return tuple(BACKBONE_MODELS)


def endoscope_camera(image_size: tuple[int, int] = (320, 320), fov_deg: float = 110.0):
    """The endoscope's camera: at the base on the axis, looking along +z, no distortion.

    Its frame is the base frame (R = I): image u grows with +x and v with +y,
    so the image is the front view as seen from the base. ``fov_deg`` is the
    horizontal field of view; 110 deg on a square sensor keeps the whole tip
    mark in view over the whole workspace (the farthest reach, 26 mm out at
    29 mm up, is 42 deg off the axis, and the mark adds 7 deg).
    """
    from ..vision.camera import Camera

    w, h = image_size
    f = (w / 2) / math.tan(math.radians(fov_deg) / 2)
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    return Camera(K=K, dist=np.zeros(5), R=np.eye(3), t=np.zeros(3), image_size=(w, h),
                  name="endoscope")


def stereo_cameras(image_size: tuple[int, int] = (640, 480)):
    """The bench's stereo pair (:func:`softcath.vision.synthetic_rig`), scaled to ``image_size``."""
    from ..vision.camera import synthetic_rig

    return synthetic_rig(image_size=image_size, focal_px=2000.0 * image_size[0] / 1280)


def device_pose_fn(model: str) -> Callable[[EndEffectorDesign, np.ndarray], tuple]:
    """``(design, pressures_pa) -> (tip (3,), backbone (n, 3))`` of the backbone model named
    (:data:`softcath.kinematics.models.BACKBONE_MODELS`: ``"paper"``, ``"rod"``)."""
    check_choice("device model", model, _device_models())
    from ..kinematics.models import get_backbone_model

    backbone_model = get_backbone_model(model)

    def pose(design: EndEffectorDesign, p: np.ndarray):
        res = backbone_model.pose(design, p)
        return np.asarray(res.tip_m, float).reshape(3), np.asarray(res.backbone_m, float)

    return pose


@dataclass(frozen=True)
class DeviceFrame:
    """What the camera delivered: images exposed at ``exposed_s``, and the truth then.

    ``images`` holds one BGR image (endoscope) or two (stereo: left, right);
    ``tip_m`` and ``pressures_pa`` are the ground truth at the exposure (for
    evaluation only: a controller must not read them).
    """

    exposed_s: float
    delivered_s: float
    images: tuple
    tip_m: np.ndarray
    pressures_pa: np.ndarray
    marker_visible: bool


class _Lag:
    """FirstOrderBackend on the device's own clock."""

    def __init__(self, design: EndEffectorDesign, tau_s: float) -> None:
        from ..hardware.first_order import FirstOrderBackend

        self.t = 0.0
        self.backend = FirstOrderBackend(design, tau_s, clock=lambda: self.t)

    @property
    def time_s(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt

    def true_pa(self) -> np.ndarray:
        return self.backend.read().measured_pa


class _Plant:
    """The firmware in simavr (lockstep) on the pneumatic plant model."""

    def __init__(self, design: EndEffectorDesign, seed: int | None) -> None:
        from ..hardware.plant import PneumaticPlant
        from ..hardware.simavr import SimavrBackend

        self.backend = SimavrBackend(design, plant=PneumaticPlant(seed=seed))

    @property
    def time_s(self) -> float:
        return self.backend.time_s

    def advance(self, dt: float) -> None:
        self.backend.advance(dt)

    def true_pa(self) -> np.ndarray:
        return np.maximum(self.backend.plant.muscle_pa, 0.0)


class SimulatedDevice:
    """A device to steer: set pressures, advance time, take the camera's frames.

    Args:
        design: the device's own parameters (not the controller's).
        pneumatics: ``"plant"`` or ``"lag"`` (module docstring).
        camera: ``"endoscope"`` or ``"stereo"``.
        fps: camera frame rate, 30-60 frames a second.
        noise_sigma: sensor noise, 8-bit levels (the vision tests use 5).
        blur_sigma_px: optical blur, pixels (the vision tests use 1).
        latency_frames: frames between exposure and delivery (1: a frame late).
        seed: seeds the image noise and the transducers.
        model: the backbone model the device runs on (``"paper"``, ``"rod"``; the
            controller keeps its own inverse kinematics of the paper's model).
    """

    def __init__(self, design: EndEffectorDesign, *, pneumatics: str = "plant",
                 camera: str = "endoscope", fps: float = 60.0, noise_sigma: float = 5.0,
                 blur_sigma_px: float = 1.0, latency_frames: int = 1, seed: int | None = 0,
                 model: str = "paper", lag_tau_s: float = 0.05) -> None:
        from ..vision.render import Scene

        check_choice("pneumatics", pneumatics, PNEUMATICS)
        check_choice("camera", camera, CAMERAS)
        self.fps = float(check_range("fps", fps, "frames/s", 30.0, 60.0))
        check_range("noise_sigma", noise_sigma, "levels", 0.0, 50.0)
        check_range("blur_sigma_px", blur_sigma_px, "px", 0.0, 10.0)
        if not (isinstance(latency_frames, int) and 0 <= latency_frames <= 10):
            raise InputError(f"latency_frames = {latency_frames!r} must be a whole number "
                             "in [0, 10]")
        self.design = design
        self.camera_kind = camera
        self.noise_sigma = float(noise_sigma)
        self.blur_sigma_px = float(blur_sigma_px)
        self.latency_frames = latency_frames
        self.model = model
        self._pose_fn = device_pose_fn(model)
        self._rng_seed = 0 if seed is None else int(seed)
        self._frame_index = 0
        if camera == "endoscope":
            self.cameras = (endoscope_camera(),)
            self.scene = Scene(tube=False)
        else:
            rig = stereo_cameras()
            self.cameras = (rig.left, rig.right)
            self.rig = rig
            self.scene = Scene()
        self._pneu = _Plant(design, seed) if pneumatics == "plant" else _Lag(design, lag_tau_s)
        self.pneumatics = pneumatics
        self.lag_tau_s = float(lag_tau_s)
        self._queue: deque = deque()
        self._hidden: list[tuple[float, float]] = []
        self._pose_key: bytes | None = None
        self._pose = None

    # ------------------------------------------------------------ pressures
    @property
    def time_s(self) -> float:
        return self._pneu.time_s

    def set_pressures(self, pressures_pa) -> np.ndarray:
        """Send set-points (Pa) to the pneumatics; returns what was sent (clamped)."""
        return self._pneu.backend.set_pressures(pressures_pa)

    def advance_to(self, t_s: float) -> None:
        """Let the pneumatics run until ``t_s`` (simulated seconds)."""
        dt = t_s - self.time_s
        if dt > 1e-9:
            self._pneu.advance(dt)

    @property
    def pressures_pa(self) -> np.ndarray:
        """The muscles' true line pressures now (Pa; ground truth)."""
        return self._pneu.true_pa()

    @property
    def measured_pa(self) -> np.ndarray:
        """What the pressure back-end's transducers read now (Pa): what a recording holds."""
        return np.asarray(self._pneu.backend.read().measured_pa, float)

    def pose(self, pressures_pa=None) -> tuple[np.ndarray, np.ndarray]:
        """Tip (3,) and backbone (n, 3), m, at ``pressures_pa`` (default: now)."""
        p = self.pressures_pa if pressures_pa is None else np.asarray(pressures_pa, float)
        # 0.1 Pa: the same pose for a line that has settled; the pressure controller may
        # overshoot 827 kPa by a fraction of a kPa, beyond which the mechanics are not posed
        p = np.clip(np.round(p, 1), 0.0, self.design.max_pressure)
        key = p.tobytes()
        if key != self._pose_key:
            self._pose = self._pose_fn(self.design, p)
            self._pose_key = key
        return self._pose

    # ------------------------------------------------------------ camera
    def hide_marker(self, start_s: float, end_s: float) -> None:
        """Hide the tip mark from the camera between two times (smoke, tissue, a glare)."""
        if not end_s > start_s:
            raise InputError(f"hide_marker: end {end_s} s must be after start {start_s} s")
        self._hidden.append((float(start_s), float(end_s)))

    def marker_visible(self, t_s: float) -> bool:
        return not any(a <= t_s < b for a, b in self._hidden)

    def _render(self, backbone: np.ndarray, visible: bool) -> tuple:
        from ..vision.render import degrade, render_view

        scene = self.scene if visible else self.scene.replace(marker=False)
        out = []
        for k, cam in enumerate(self.cameras):
            img = render_view(cam, backbone, scene, supersample=2)
            if self.noise_sigma or self.blur_sigma_px:
                img = degrade(img, noise_sigma=self.noise_sigma,
                              blur_sigma_px=self.blur_sigma_px,
                              seed=self._rng_seed * 100003 + self._frame_index * 2 + k)
            out.append(img)
        return tuple(out)

    def view_at(self, pressures_pa, visible: bool = True) -> tuple:
        """The camera's images of this device with its muscles at ``pressures_pa`` (Pa).

        For a device whose pneumatics run elsewhere (the teleoperation
        back-end, in real time): this device's mechanics and camera at the
        pressures measured there, with no latency of its own; ``visible=False``
        hides the mark (what :meth:`hide_marker` does on the device's own clock).
        """
        _, backbone = self.pose(pressures_pa)
        images = self._render(backbone, bool(visible))
        self._frame_index += 1
        return images

    def capture(self) -> DeviceFrame | None:
        """Expose a frame now; returns the frame delivered now (``latency_frames`` old).

        Call it once per frame period (every ``1 / fps`` s). The first
        ``latency_frames`` calls return None: nothing has arrived yet.
        """
        t = self.time_s
        p = self.pressures_pa.copy()
        tip, backbone = self.pose(p)
        visible = self.marker_visible(t)
        images = self._render(backbone, visible)
        self._frame_index += 1
        self._queue.append((t, images, tip.copy(), p, visible))
        if len(self._queue) <= self.latency_frames:
            return None
        t0, imgs, tip0, p0, vis0 = self._queue.popleft()
        return DeviceFrame(t0, t, imgs, tip0, p0, vis0)

    def close(self) -> None:
        close = getattr(self._pneu.backend, "close", None)
        if close is not None:
            close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
