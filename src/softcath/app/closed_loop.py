"""The closed loop of the teleoperation page: camera frame -> tip tracker -> controller.

``softcath teleop --closed-loop`` steers a simulated device that is not the
controller's model, on what the endoscope's own camera sees of it
(docs/closed-loop.md has the device, the tracker and the controller;
docs/teleop.md the page):

* **The device** is the design with its uncertain parameters drawn
  (:func:`softcath.sim.draw_mismatch`, ``--mismatch PCT``, ``--seed N``); its
  muscles are driven by the session's own back-end (``sim`` or ``simavr``),
  so its pressures are the ones the back-end measures. The controller knows
  only the nominal design.
* **The camera** (:func:`softcath.sim.endoscope_camera`, on the axis at the
  base looking along +z, the paper's front view) renders the device at those
  pressures with noise and blur (:meth:`softcath.sim.SimulatedDevice.view_at`)
  in a process of its own (:class:`softcath.control.pose_worker.PoseProcess`):
  the device's mechanics and the rendering cost about 20 ms a frame, which in
  the control process would hold the interpreter lock its 200 Hz loop needs.
* **The camera-rate loop** (:class:`CameraServo`, a thread of the control
  process): each frame period it takes the frame exposed one period earlier
  (a frame of latency, as :class:`~softcath.sim.SimulatedDevice` delivers),
  exposes the next at the pressures the back-end measures now, finds the
  mark (:class:`softcath.vision.track.TipTracker`), turns it into the
  front-view tip at the model's tip height
  (:func:`softcath.vision.track.front_view_tip`) and updates the controller
  (:class:`softcath.control.servo.ServoController`) toward the loop's target.
  The control loop keeps its own rate and sends the controller's latest
  set-points (:meth:`softcath.control.ControlLoop.set_feedback`), and every
  step records the measured tip (``measured_tip_m``, NaN when not measured).
* **Closing the loop** hands the controller the set-points the loop is
  sending (:meth:`~softcath.control.servo.ServoController.start_from`): the
  loop holds them until the controller has taken them over, its first update
  holds them too, and from there every set-point moves within its rate limit.
  **Opening** it gives the set-points back to the inverse kinematics at once.
  The camera keeps measuring while the loop is open.
* **E-stop and vent** are the loop's own and override everything here;
  while the loop is E-stopped the controller is held at rest, so after a
  reset it starts from the vented muscles.
* **Lost tracking**: the controller holds the last pressures it sent while it
  saw the tip, then follows a moved target on the model alone; every step
  says so in its flags (``tracking_lost``, ``servo_hold``,
  ``servo_open_loop_fallback``) and the page in its banner.
* **A slow camera** (a frame more than :data:`MAX_FRAME_GAP_S` after the one
  before: the simulated camera on a busy machine) is not used to close the
  loop: its measurement is recorded but the controller gets none (flag
  ``camera_slow``), so it holds as for a lost mark instead of cycling.
* **The image for the page**: the newest frame as JPEG, ``image_hz`` times a
  second, with the mark's and the target's image points beside it (the page
  draws them on it).
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..design import EndEffectorDesign
from ..errors import InputError, check_range
from ..units import MM, MS

__all__ = ["ClosedLoopSpec", "CameraServo", "EndoscopeView", "DEFAULT_CAMERA_FPS",
           "DEFAULT_IMAGE_HZ"]

#: Camera frames a second on the page's loop: the issue's floor for the loop (30 Hz);
#: 60 costs twice the processor for the rendering on a shared machine.
DEFAULT_CAMERA_FPS = 30.0
#: Images a second sent to the page: enough to point with, little next to the loop.
DEFAULT_IMAGE_HZ = 12.0
#: How long the loop waits for a frame before it counts it as missing, s.
_FRAME_TIMEOUT_S = 1.0
#: The interpreter's switch interval in a process with the camera's loop, s.
_SWITCH_INTERVAL_S = 0.0005
#: The longest a frame may come after the one before and still close the loop, s. The
#: controller's gains are set for a camera at 30-60 frames a second; with frames further
#: apart (a frame of latency each) it cycles. Measured in simulated time, a 10 % device
#: (seed 3), steps to three targets: settled with a frame every 50 ms, cycling by up to
#: 4 mm at 60 ms and 13 mm at 75 ms.
MAX_FRAME_GAP_S = 0.05


@dataclass(frozen=True)
class ClosedLoopSpec:
    """How ``teleop --closed-loop`` builds its simulated device and camera (picklable)."""

    #: the device's uncertain parameters drawn within +-this %, muscle angles +-pct/3 deg
    mismatch_pct: float = 15.0
    #: seeds the draw and the image noise
    seed: int = 0
    #: camera frames a second (30-60, as softcath.sim.SimulatedDevice)
    fps: float = DEFAULT_CAMERA_FPS
    #: sensor noise, 8-bit levels, and optical blur, px (the vision tests' levels)
    noise_sigma: float = 5.0
    blur_sigma_px: float = 1.0
    #: JPEG images a second for the page
    image_hz: float = DEFAULT_IMAGE_HZ
    #: start with the loop closed (the page's toggle opens and closes it)
    closed: bool = True
    #: the backbone model the device runs on ("paper", "rod")
    model: str = "paper"

    def __post_init__(self) -> None:
        check_range("--mismatch", self.mismatch_pct, "%", 0.0, 40.0)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise InputError(f"--seed {self.seed!r} must be a whole number")
        check_range("--camera-fps", self.fps, "frames/s", 30.0, 60.0)
        check_range("noise", self.noise_sigma, "levels", 0.0, 50.0)
        check_range("blur", self.blur_sigma_px, "px", 0.0, 10.0)
        check_range("--image-hz", self.image_hz, "Hz", 1.0, 30.0)


class EndoscopeView:
    """The simulated device seen by the endoscope camera, as a "pose" for a PoseProcess.

    ``pose(request)`` takes ``(p_R, p_G, p_B[, visible])`` (Pa; ``visible`` 0
    hides the mark) and returns the device's tip (3,) m and the camera's
    8-bit BGR image. The device is built on first use, in the process that
    renders (it is not pickled).
    """

    def __init__(self, device_design: EndEffectorDesign, spec: ClosedLoopSpec) -> None:
        self.device_design = device_design
        self.spec = spec
        self._device = None

    def __getstate__(self) -> dict[str, Any]:
        return {"device_design": self.device_design, "spec": self.spec, "_device": None}

    def device(self):
        if self._device is None:
            from ..sim import SimulatedDevice

            s = self.spec
            self._device = SimulatedDevice(
                self.device_design, pneumatics="lag", camera="endoscope", fps=s.fps,
                noise_sigma=s.noise_sigma, blur_sigma_px=s.blur_sigma_px, seed=s.seed,
                model=s.model)
        return self._device

    def pose(self, request) -> tuple[np.ndarray, np.ndarray]:
        r = np.asarray(request, float).reshape(-1)
        p = np.clip(np.nan_to_num(r[:3]), 0.0, self.device_design.max_pressure)
        visible = r.size < 4 or r[3] > 0.5
        dev = self.device()
        tip, _ = dev.pose(p)
        (image,) = dev.view_at(p, visible)
        return tip, image


def _nan2() -> np.ndarray:
    return np.full(2, np.nan)


class CameraServo:
    """The camera-rate closed loop beside a :class:`softcath.control.ControlLoop`.

    Args:
        design: the nominal design (the controller's model, the loop's).
        loop: the control loop; its latest step gives the measured pressures,
            and it sends this loop's set-points (``loop.set_feedback``).
        spec: :class:`ClosedLoopSpec`.
        settings: the controller's :class:`~softcath.control.servo.ServoSettings`.
        view: what renders the frames (default :class:`EndoscopeView` of the
            drawn device); it runs in a child process.
    """

    def __init__(self, design: EndEffectorDesign, loop, spec: ClosedLoopSpec | None = None,
                 *, settings=None, view=None) -> None:
        from ..control.servo import ServoController
        from ..sim import draw_mismatch, endoscope_camera
        from ..vision.render import Scene
        from ..vision.track import TipTracker

        self.design = design
        self.spec = spec or ClosedLoopSpec()
        self.loop = loop
        self.mismatch = draw_mismatch(design, self.spec.mismatch_pct, self.spec.seed)
        self.camera = endoscope_camera()
        self.tracker = TipTracker(self.camera, Scene(tube=False).marker_radius)
        self.controller = ServoController(design, settings, solver=loop.solver)
        self.view = view if view is not None else EndoscopeView(self.mismatch.design, self.spec)
        self._lock = threading.Lock()
        self._closed = bool(self.spec.closed)
        self._want_handover = self._closed  # until the loop hands over what it sends
        self._takeover: np.ndarray | None = None
        self._command: np.ndarray | None = None
        self._flags: tuple[str, ...] = ()
        self._measured = _nan2()
        self._target = np.zeros(2)
        self._mode = "closed_loop" if self._closed else "open_loop"
        self._lost = 0
        self._hidden_until = -math.inf
        self._image: tuple[int, bytes, dict[str, Any]] | None = None
        self._last_image_mono = -math.inf
        self._frames = 0
        self._late = 0
        self._missing = 0
        self._lost_total = 0
        self._slow_run = 0
        self._slow_total = 0
        self._track_ms: list[float] = []
        self._rate_hz = 0.0
        self.error: str | None = None
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._proc = None
        self._t0 = time.monotonic()

    # ------------------------------------------------------------------ the loop's side
    def feedback(self, target_m: np.ndarray, last_sent_pa: np.ndarray):
        """The control loop's hook (``ControlLoop.set_feedback``): called every tick."""
        with self._lock:
            self._target = np.array(target_m, float)
            measured = self._measured
            if not self._closed:
                return None, measured, ()
            if self._want_handover:
                # Hold what the loop sends until the controller has taken it over.
                self._takeover = np.array(last_sent_pa, float)
                self._command = self._takeover.copy()
                self._flags = ("servo_closed_loop",)
                self._want_handover = False
            return self._command, measured, self._flags

    # ------------------------------------------------------------------ commands
    def set_closed(self, on: bool) -> None:
        """Close (True) or open the loop."""
        if not isinstance(on, bool):
            raise InputError(f"closed loop 'on' must be true or false, got {str(on)[:40]!r}")
        with self._lock:
            if on and not self._closed:
                self._want_handover = True
                self._command = None
            self._closed = on
            if not on:
                self._command = None
                self._flags = ()
                self._mode = "open_loop"

    def restart(self) -> None:
        """After a reset: take over again from what the loop sends (the vented muscles)."""
        with self._lock:
            if self._closed:
                self._want_handover = True
                self._command = None

    @property
    def closed(self) -> bool:
        with self._lock:
            return self._closed

    def pixel_to_target_m(self, u_px: float, v_px: float) -> np.ndarray:
        """The front-view point (x, y) m seen at image pixel (u, v): its ray at the model's
        tip height there (the way the tracker turns the mark into the tip)."""
        from ..vision.track import ray_at_height

        w, h = self.camera.image_size
        for name, v, hi in (("u_px", u_px, w), ("v_px", v_px, h)):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(f"camera {name} must be a number of pixels, got "
                                 f"{str(v)[:40]!r}")
            check_range(f"camera {name}", v, "px", 0.0, float(hi))
        ray = self.camera.rays(np.array([[u_px, v_px]], float))[0]
        # start from the straight device's height: the tip's height changes slowly
        start = self.design.backbone_length
        return ray_at_height(self.camera, ray, self.controller.height_at, start)

    def target_to_pixel(self, target_m) -> list[float] | None:
        """Where the camera sees the front-view point at the model's tip height (px)."""
        t = np.asarray(target_m, float).reshape(2)
        if not np.all(np.isfinite(t)):
            return None
        z = self.controller.height_at(t)
        uv = self.camera.project(np.array([t[0], t[1], z]))
        return None if not np.all(np.isfinite(uv)) else [round(float(c), 2) for c in uv]

    def hide_marker(self, duration_s: float) -> None:
        """Hide the tip mark from the camera for ``duration_s`` from now (smoke, a glare)."""
        check_range("hide duration", duration_s, "s", 0.0, 60.0, low_open=True)
        with self._lock:
            self._hidden_until = time.monotonic() + float(duration_s)

    # ------------------------------------------------------------------ life
    def start(self, timeout_s: float = 120.0) -> None:
        """Start the camera's process and the camera-rate loop; wait for the first frames."""
        if self._thread is not None:
            return
        # The loop's thread waits for the interpreter lock while this one tracks the mark
        # (3-5 ms a frame): at Python's default switch interval (5 ms) that is a whole
        # tick of the 200 Hz loop. Measured (15 s, load 6-7 on 2 cores, SCHED_FIFO): 30
        # of 3000 ticks missed at 5 ms, none at 0.5 ms (docs/performance.md).
        sys.setswitchinterval(min(sys.getswitchinterval(), _SWITCH_INTERVAL_S))
        self._thread = threading.Thread(target=self._run_safely, name="softcath-camera",
                                        daemon=True)
        self._thread.start()
        self._ready.wait(timeout_s)
        if self.error is not None:
            raise InputError(f"the simulated endoscope camera did not start: {self.error}")

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None

    # ------------------------------------------------------------------ the camera's loop
    def _run_safely(self) -> None:
        try:
            self._run()
        except Exception as exc:  # noqa: BLE001 - said in the state; the set-points hold
            self.error = f"{type(exc).__name__}: {exc}"[:300]
        finally:
            self._ready.set()
            # No new measurements from here: the loop holds the controller's last
            # set-points (until an E-stop, a reset or opening the loop), and says so.
            with self._lock:
                self._measured = _nan2()
                if self._closed and not self._stop.is_set():
                    self._flags = ("servo_hold", "tracking_lost", "camera_stopped")
                    self._mode = "hold"

    def _run(self) -> None:
        from ..control.pose_worker import PoseProcess

        # nice 0: the simulated camera is the device's and keeps its frame rate
        proc = self._proc = PoseProcess(self.view, rate_hz=4 * self.spec.fps, nice=0)
        try:
            if not proc.wait_ready(120.0):
                raise RuntimeError(proc.last_error or "the camera's process did not start")
            self._frames_loop(proc)
        finally:
            proc.close()

    def _exposure_request(self) -> np.ndarray:
        rec = self.loop.latest()
        p = np.zeros(3) if rec is None else np.asarray(rec.measured_pa, float)
        with self._lock:
            visible = time.monotonic() >= self._hidden_until
        return np.array([*np.nan_to_num(p), 1.0 if visible else 0.0])

    def _frames_loop(self, proc) -> None:
        period = 1.0 / self.spec.fps
        t0 = self._t0 = time.monotonic()
        proc.post(self._exposure_request())
        exposed = 0.0
        k = 1
        rate_t0, rate_n = t0, 0
        last = t0
        while not self._stop.is_set():
            due = t0 + k * period
            if self._stop.wait(max(0.0, due - time.monotonic())):
                return
            frame = self._wait_frame(proc)
            now = time.monotonic()
            proc.post(self._exposure_request())
            self._ready.set()
            self.process_frame(now - t0, None if frame is None else frame[2], exposed,
                               slow=now - last > MAX_FRAME_GAP_S)
            exposed, last = now - t0, now
            rate_n += 1
            if now - rate_t0 >= 2.0:
                self._rate_hz = rate_n / (now - rate_t0)
                rate_t0, rate_n = now, 0
            late = math.floor((time.monotonic() - t0) / period) - k
            if late >= 1:  # the frame came or was processed late: the next one now
                self._late += late
                k += late
            k += 1

    def _wait_frame(self, proc):
        deadline = time.monotonic() + _FRAME_TIMEOUT_S
        while not self._stop.is_set():
            done = proc.poll()
            if done is not None:
                return done
            if not proc.alive:
                raise RuntimeError("the camera's process ended")
            if time.monotonic() > deadline:
                self._missing += 1
                return None
            time.sleep(0.001)
        return None

    def process_frame(self, t: float, image: np.ndarray | None, exposed: float, *,
                      slow: bool = False) -> None:
        """One frame at ``t`` (s, this loop's clock), exposed at ``exposed``: track the
        mark, measure the tip, update the controller; the image for the page now and then.

        The camera's thread calls it; ``image`` None is a frame that did not come;
        ``slow``: it came too late to close the loop with (:data:`MAX_FRAME_GAP_S`).
        """
        from ..vision.track import front_view_tip

        c0 = time.perf_counter()
        obs = self.tracker.update(image) if image is not None else None
        measured = None
        if obs is not None:
            with contextlib.suppress(InputError):
                measured = front_view_tip(obs, self.camera, self.controller.height_at)
        track_ms = (time.perf_counter() - c0) / MS
        rec = self.loop.latest()
        estopped = bool(rec is not None and rec.estop)
        with self._lock:
            target = self._target.copy()
            takeover, self._takeover = self._takeover, None
            closed = self._closed and not self._want_handover
            if estopped and self._closed:
                # Vented: the controller starts again from the vented muscles after a reset.
                self._want_handover = True
                closed = False
        ctl = self.controller
        if takeover is not None:
            ctl.start_from(takeover, target)
        ctl.set_target(target)
        flags: tuple[str, ...] = ()
        mode = "open_loop"
        if closed:
            cmd = ctl.update(t, None if slow else measured, exposed)
            mode = cmd.mode
            flags = (f"servo_{cmd.mode}", *cmd.flags, *(("camera_slow",) if slow else ()))
        with self._lock:
            self._measured = _nan2() if measured is None else np.asarray(measured, float)
            if closed and self._closed and not self._want_handover and self._takeover is None:
                self._command = cmd.pressures_pa.copy()
                self._flags = flags
                self._mode = mode
            elif not self._closed:
                self._mode = "open_loop"
            self._lost = 0 if measured is not None else self._lost + 1
            self._lost_total += measured is None
            self._slow_run = self._slow_run + 1 if slow else 0
            self._slow_total += slow
            self._frames += 1
            self._track_ms.append(track_ms)
            if len(self._track_ms) > 600:
                del self._track_ms[:300]
        if image is not None and time.monotonic() - self._last_image_mono >= 1.0 / \
                self.spec.image_hz:
            self._last_image_mono = time.monotonic()
            self._publish_image(image, obs, target, exposed)

    def _publish_image(self, image: np.ndarray, obs, target: np.ndarray, exposed: float) -> None:
        import cv2

        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 80])
        if not ok:
            return
        meta = {"exposed_s": round(exposed, 4),
                "marker_px": None if obs is None else [round(float(c), 2) for c in obs.uv_px],
                "target_px": self.target_to_pixel(target),
                "image_size_px": list(self.camera.image_size)}
        with self._lock:
            n = 0 if self._image is None else self._image[0] + 1
            meta["frame"] = n
            self._image = (n, buf.tobytes(), meta)

    # ------------------------------------------------------------------ views
    def latest_image(self) -> tuple[int, bytes, dict[str, Any]] | None:
        """The newest JPEG for the page: (number, bytes, what is drawn on it), or None."""
        with self._lock:
            return self._image

    def status(self) -> dict[str, Any]:
        """What the page shows of the closed loop (mm)."""
        with self._lock:
            closed, mode, lost = self._closed, self._mode, self._lost
            measured = self._measured
            frames, slow = self._frames, self._slow_run
        lost_now = lost > self.controller.settings.lost_frames
        return {"closed_loop": closed, "mode": mode,
                "tracking": "starting" if frames == 0 else ("lost" if lost_now else "ok"),
                "lost_frames": lost,
                # frames in a row too late to close the loop with (a busy machine)
                "camera_slow": slow > self.controller.settings.lost_frames,
                "measured_tip_mm": None if not np.all(np.isfinite(measured))
                else np.round(measured / MM, 3).tolist(),
                "frames": frames, "camera_hz": round(self._rate_hz, 1),
                "error": self.error}

    def config(self) -> dict[str, Any]:
        """The camera and the device, for the page (once)."""
        K = self.camera.K
        return {"image_size_px": list(self.camera.image_size), "fps": self.spec.fps,
                "image_hz": self.spec.image_hz,
                "focal_px": round(float(K[0, 0]), 4),
                "principal_point_px": [round(float(K[0, 2]), 4), round(float(K[1, 2]), 4)],
                "noise_levels": self.spec.noise_sigma, "blur_px": self.spec.blur_sigma_px,
                "device": json.loads(json.dumps(self.mismatch.summary(), default=float))}

    def stats(self) -> dict[str, Any]:
        with self._lock:
            trk = np.array(self._track_ms)
            out = {"frames": self._frames, "late_frames": self._late,
                   "missing_frames": self._missing, "frames_without_tip": self._lost_total,
                   "frames_too_slow": self._slow_total,
                   "camera_hz": round(self._rate_hz, 2), "error": self.error}
        out["track_ms_p50"] = round(float(np.percentile(trk, 50)), 3) if trk.size else None
        out["track_ms_p99"] = round(float(np.percentile(trk, 99)), 3) if trk.size else None
        return out
