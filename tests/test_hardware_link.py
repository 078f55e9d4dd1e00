"""The serial link and the serial back-end, against the firmware's own logic on the host.

``FakeBoard`` is a pyserial-like port whose far end is ``libfwcore.so`` (the
firmware's C logic compiled for the host), ticked at about 1 kHz by a thread:
the link, the back-end, reconnects and timeouts run as against a board,
without simavr.
"""

from __future__ import annotations

import struct
import threading
import time

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.errors import BackendError, InputError
from softcath.hardware import open_backend
from softcath.hardware import protocol as P
from softcath.hardware.firmware import ensure_built, toolchain_missing
from softcath.hardware.linked import SerialBackend
from support.extras import need

pytestmark = pytest.mark.skipif(toolchain_missing() is not None,
                                reason=str(toolchain_missing()))

ZERO_KPA_CODE = 102  # 0.5 V at 0 kPa -> floor(0.5 * 1024 / 5)


class FakeBoard:
    """A serial port whose far end is the firmware logic; see the module docstring."""

    instances: list[FakeBoard] = []

    def __init__(self, port, baudrate=None, timeout=0.02, write_timeout=None, silent=False):
        ensure_built()
        from softcath.hardware.fwlib import FirmwareCore

        self.core = FirmwareCore()
        self.timeout = timeout
        self.silent = silent
        self.codes = [ZERO_KPA_CODE] * 3 + [512, 512]
        self.fail_next_read = False
        self._buf = bytearray()
        self._lock = threading.Lock()
        self._open = True
        self.writes = 0
        self._thread = threading.Thread(target=self._tick, daemon=True)
        self._thread.start()
        FakeBoard.instances.append(self)

    def _tick(self):
        while self._open:
            with self._lock:
                out = self.core.tick(self.codes)
                if out and not self.silent:
                    self._buf += out
            time.sleep(0.001)

    @property
    def in_waiting(self):
        return len(self._buf)

    def write(self, data):
        if not self._open:
            raise OSError("port closed")
        self.writes += 1
        with self._lock:
            replies = self.core.feed(bytes(data))
            if not self.silent:
                self._buf += replies
        return len(data)

    def read(self, n=1):
        if self.fail_next_read:
            self.fail_next_read = False
            raise OSError("device reports readiness to read but returned no data")
        deadline = time.monotonic() + self.timeout
        while not self._buf and time.monotonic() < deadline:
            time.sleep(0.0005)
        with self._lock:
            out = bytes(self._buf[:n])
            del self._buf[:n]
        return out

    def close(self):
        self._open = False


def _wait(pred, timeout=2.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return False


@pytest.fixture
def backend():
    FakeBoard.instances.clear()
    b = SerialBackend(PAPER_PROTOTYPE, "fake", serial_factory=FakeBoard)
    yield b
    b.close()


def test_hello_reports_the_firmware_limits(backend):
    info = backend.info
    assert info.proto_version == P.PROTO_VERSION
    assert info.max_setpoint_pa == 827e3          # paper, sec. 2
    assert info.heartbeat_timeout_ms == 240  # FW_HEARTBEAT_TIMEOUT_MS (docs/firmware.md)
    assert info.tick_hz == 1000  # the 1 kHz control tick


def test_setpoints_are_clamped_on_the_host_and_reported_back(backend):
    sent = backend.set_pressures([900e3, -5e3, 100e3])
    np.testing.assert_allclose(sent, [827e3, 0.0, 100e3])
    assert _wait(lambda: backend.link.latest is not None
                 and backend.link.latest.setpoints_pa[0] == 827e3)
    state = backend.read()
    np.testing.assert_allclose(state.setpoints_pa, [827e3, 0.0, 100e3])
    assert state.link_ok and not state.faults
    with pytest.raises(InputError, match="finite"):
        backend.set_pressures([np.nan, 0, 0])


def test_the_firmware_clamps_what_bypasses_the_host(backend):
    ack = backend.request(P.MSG_SETPOINT, struct.pack("<3H", 10000, 65535, 8270))
    assert ack.result == P.ACK_CLAMPED
    np.testing.assert_allclose(ack.accepted_pa, [827e3, 827e3, 827e3])


def test_estop_latches_until_reset(backend):
    backend.set_pressures([300e3, 0, 0])
    backend.estop()
    assert _wait(lambda: backend.read().estop)
    assert "estop" in backend.read().faults
    ack = backend.request(P.MSG_SETPOINT, P.encode_setpoints([300e3, 0, 0]))
    assert ack.result == P.ACK_REFUSED
    backend.reset()
    assert _wait(lambda: not backend.read().estop)
    backend.set_pressures([300e3, 0, 0])
    assert _wait(lambda: backend.read().setpoints_pa[0] == 300e3)


def test_gains_are_checked_by_the_firmware(backend):
    backend.set_gains(P.Gains(0.01, 0.02, 0.0, 0.01))
    with pytest.raises(P.ProtocolError):
        backend.set_gains(P.Gains(10.0, 0.0, 0.0))  # above FW_KP_MAX: refused on the host
    ack = backend.request(P.MSG_GAINS, struct.pack("<BiiiH", 7, 1, 1, 1, 1))
    assert ack.result == P.ACK_BAD_PAYLOAD  # muscle 7 does not exist


def test_heartbeats_keep_the_watchdog_quiet_and_silence_trips_it(backend):
    # the control loop's calls feed the watchdog (every 20 ms here, as a 50 Hz loop)...
    backend.set_pressures([200e3, 0, 0])
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        backend.heartbeat()
        time.sleep(0.02)
    assert "watchdog" not in backend.read().faults
    # ...and nothing else does: when the calls stop, the firmware vents, though the
    # back-end, its link and this process are alive
    assert _wait(lambda: "watchdog" in backend.read().faults, timeout=1.0)
    assert backend.link.latest.bleed.tolist() == [1.0, 1.0, 1.0]  # every muscle vented


def test_an_estop_whose_first_frame_is_corrupted_still_lands(backend):
    backend.set_pressures([300e3, 300e3, 0])
    assert _wait(lambda: backend.read().setpoints_pa[0] == 300e3)
    backend.link.corrupt_next(P.MSG_ESTOP)  # one flipped bit on the wire
    backend.estop()  # does not raise; resends until the firmware confirms
    state = backend.read()
    assert state.estop and "estop_unconfirmed" not in state.faults
    assert backend.vent_confirmed() and backend.estop_frames >= 2
    assert backend.link.latest.bleed.tolist() == [1.0, 1.0, 1.0]


def test_an_estop_stays_asserted_until_the_host_resets_it(backend):
    backend.estop()
    assert backend.vent_confirmed()
    # the E-stop is cleared behind the back-end's back (another program, a reboot)
    backend.link.send(P.MSG_RESET)
    assert _wait(lambda: backend.link.latest is not None
                 and "estop" not in backend.link.latest.flags, timeout=1.0)
    # the keeper sees it in the telemetry and asserts it again
    assert _wait(backend.vent_confirmed, timeout=1.0)
    assert "estop" in backend.read().faults
    # set-points are not sent while it is asserted; reset() ends it
    np.testing.assert_array_equal(backend.set_pressures([300e3, 0, 0]), 0.0)
    backend.reset()
    backend.set_pressures([300e3, 0, 0])
    assert _wait(lambda: backend.read().setpoints_pa[0] == 300e3)
    assert not backend.read().estop


def test_an_estop_over_a_dead_line_is_reported_unconfirmed(backend):
    board = FakeBoard.instances[-1]
    board.silent = True  # nothing more comes back from the board (a dead receive line)
    time.sleep(0.6)      # the last telemetry goes stale (link timeout 0.5 s)
    backend.estop(wait_s=0.1)  # returns: the assertion goes on in the keeper
    state = backend.read()
    assert "estop_unconfirmed" in state.faults and not state.link_ok
    frames = backend.estop_frames
    time.sleep(0.1)
    assert backend.estop_frames > frames  # still resending


def test_the_link_reconnects_after_a_read_error(backend):
    board = FakeBoard.instances[-1]
    board.fail_next_read = True
    assert _wait(lambda: backend.link.reconnects >= 1)
    assert backend.link.last_error and "read failed" in backend.link.last_error
    # the new port is a fresh board object; the link talks to it
    assert backend.request(P.MSG_CONFIG, P.encode_config(10)).result == P.ACK_OK


def test_a_silent_device_times_out():
    def silent(*a, **k):
        return FakeBoard(*a, silent=True, **k)

    with pytest.raises(BackendError, match="did not answer"):
        SerialBackend(PAPER_PROTOTYPE, "fake", serial_factory=silent, boot_wait_s=0.5)


def test_open_backend_serial_errors():
    need("hardware")
    with pytest.raises(InputError, match="needs a port"):
        open_backend("serial", PAPER_PROTOTYPE)
    with pytest.raises(BackendError, match="cannot open serial port"):
        open_backend("serial:/dev/softcath-no-such-port", PAPER_PROTOTYPE)
    with pytest.raises(InputError, match="speed"):
        open_backend("simavr:fast", PAPER_PROTOTYPE)


def test_telemetry_reaches_subscribers(backend):
    q = backend.link.subscribe()
    t = q.get(timeout=2.0)
    assert isinstance(t, P.Telemetry)
    backend.link.unsubscribe(q)
    stats = backend.link.stats()
    assert stats.telemetry_frames >= 1 and stats.rx_crc_errors == 0
