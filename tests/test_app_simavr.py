"""The teleoperation server driving the ATmega2560 firmware in simavr (the ``simavr`` back-end).

The page and API are the same as on the simulator; here the set-points go
over the wire protocol to the firmware, whose PID holds the simulated
pneumatics, and the measured pressures come back from it.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="needs the web extra: pip install 'softcath[web]'")
pytest.importorskip("httpx", reason="needs httpx (the dev extra)")

from fastapi.testclient import TestClient

from softcath import PAPER_PROTOTYPE
from softcath.app.server import create_app
from softcath.hardware import open_backend
from softcath.hardware.firmware import ensure_built, toolchain_missing
from support.app import make_session, wait_for

pytestmark = [pytest.mark.simavr,
              pytest.mark.skipif(toolchain_missing() is not None,
                                 reason=str(toolchain_missing()))]


def test_stick_reaches_the_firmware_and_estop_vents_it():
    ensure_built()
    backend = open_backend("simavr", PAPER_PROTOTYPE)
    session = make_session(backend=backend, silence_s=5.0)
    with TestClient(create_app(session)) as c:
        # The link is up once the firmware's first telemetry has arrived.
        st = wait_for(lambda: (s := c.get("/api/state").json())["link"] == "ok" and s,
                      timeout=20)
        assert st["backend"] == "simavr"
        assert c.post("/api/stick", json={"x": 300, "y": 200}).status_code == 200

        def holding():
            s = c.get("/api/state").json()
            c.post("/api/heartbeat")
            setp, meas = np.array(s["pressures_kpa"]), np.array(s["measured_kpa"])
            # The firmware's PID holds each set-point to within a few kPa.
            return max(setp) > 300 and np.all(np.abs(meas - setp) < 15.0) and s

        st = wait_for(holding, timeout=20)
        assert st["link"] == "ok" and not st["estop"]
        assert c.post("/api/estop").status_code == 200
        st = wait_for(lambda: (s := c.get("/api/state").json())["estop"]
                      and max(s["measured_kpa"]) < 5.0 and s, timeout=20)
        assert st["pressures_kpa"] == [0.0, 0.0, 0.0]
