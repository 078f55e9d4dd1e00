"""A simulated device that is not the model, and closed-loop runs on it.

:mod:`~softcath.sim.mismatch` draws a device whose uncertain parameters
differ from the design (seeded), :mod:`~softcath.sim.device` puts its
mechanics behind pneumatics and a camera, and :mod:`~softcath.sim.closed_loop`
steers it with :class:`softcath.control.servo.ServoController` on what the
camera sees (docs/closed-loop.md). This package sits below ``softcath.vision``
in the layering: it uses the mechanics, the pressure back-ends, the renderer
and the controller; nothing above imports it.
"""

from .device import DeviceFrame, SimulatedDevice, endoscope_camera
from .mismatch import MISMATCH_PARAMETERS, Mismatch, draw_mismatch

__all__ = ["SimulatedDevice", "DeviceFrame", "endoscope_camera", "draw_mismatch", "Mismatch",
           "MISMATCH_PARAMETERS"]
