"""The teleoperation app: a browser page that drives the end-effector live (paper, section 5.2).

``softcath teleop`` serves it; :func:`create_app` builds the FastAPI app around
a :class:`TeleopSession` (the control loop on a back-end, with recording and
the safety rules) or a :class:`ReplaySession` (a recording played back).
Needs the ``web`` extra (FastAPI, uvicorn, websockets).
"""

from ..extras import require

require("web", what="softcath.app (the teleoperation page)")

from ..errors import CommandRefused
from .replay import ReplaySession
from .server import ServerThread, create_app
from .session import TeleopSession

__all__ = ["create_app", "TeleopSession", "ReplaySession", "CommandRefused", "ServerThread"]
