"""A watchdog reset mid-session (no bootloader wait): the host notices it and holds vented."""

from __future__ import annotations

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.hardware.firmware import artifact, toolchain_missing

pytestmark = [pytest.mark.simavr,
              pytest.mark.skipif(toolchain_missing() is not None,
                                 reason=str(toolchain_missing()))]


def test_a_watchdog_reset_is_noticed_and_held_vented_until_reset():
    from softcath.hardware.simavr import SimavrBackend

    # softcath_test.elf hangs its main loop on frame type 0x7E (FW_TEST_HOOKS)
    with SimavrBackend(PAPER_PROTOTYPE, elf=str(artifact("test_elf"))) as b:
        b.set_pressures([400e3, 0, 0])
        b.advance(0.3)
        b.link.send(0x7E)
        for _ in range(40):  # the loop keeps streaming 400 kPa every 10 ms
            sent = b.set_pressures([400e3, 0, 0])
            b.advance(0.01)
        assert b.last_state.resets == 1
        assert b.device_reset_pending and "device_reset" in b.read().faults
        np.testing.assert_array_equal(sent, 0.0)
        np.testing.assert_array_equal(b.read().setpoints_pa, 0.0)
        assert b.plant.muscle_pa.max() < 20e3
        b.reset()
        b.set_pressures([400e3, 0, 0])
        b.advance(0.3)
        assert not b.device_reset_pending
        assert b.plant.muscle_pa[0] > 350e3
