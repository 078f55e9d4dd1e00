"""End to end: the real firmware ELF in simavr, the Python plant, the pyserial link on a pty.

Every test runs in lockstep simulated time (deterministic, unthrottled); the
targets are those of the firmware issue: a 0 -> 689.4 kPa step with at most
5 % overshoot, 3 kPa steady-state error and 300 ms settling; venting within
250 ms of the last heartbeat and below 20 kPa within 1 s; at most 30 % of the
CPU for the 1 kHz tick; no set-point above 827 kPa accepted (paper, sec. 2).
"""

from __future__ import annotations

import json
import struct
import threading
import time

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.cli import main
from softcath.hardware import hil, open_backend
from softcath.hardware import protocol as P
from softcath.hardware.firmware import artifact, toolchain_missing
from support.extras import need

need("hardware")  # the link to the simulated board is pyserial on a pty

pytestmark = [pytest.mark.simavr,
              pytest.mark.skipif(toolchain_missing() is not None,
                                 reason=str(toolchain_missing()))]

MAX_PA = 827e3  # paper, section 2: the working maximum, also FW_MAX_SETPOINT_DKPA


@pytest.fixture
def sim():
    from softcath.hardware.simavr import SimavrBackend

    b = SimavrBackend(PAPER_PROTOTYPE)
    yield b
    b.close()


def test_cpu_use_with_a_host_streaming_setpoints_at_200_hz(sim):
    sim.set_pressures([689.4e3, 413e3, 551.6e3])  # paper, Figs. 15-18
    sim.advance(0.3)
    sim.reset_load()
    for _ in range(200):
        sim.set_pressures([689.4e3, 413e3, 551.6e3])
        sim.advance(0.005)
    assert sim.cpu_load <= 0.30
    assert "overrun" not in sim.read().faults


def _burst(kind: str) -> bytes:
    if kind == "hello":
        frames = [P.build_frame(P.MSG_HELLO, i) for i in range(100)]
    elif kind == "setpoint":
        sp = P.encode_setpoints([689.4e3, 413e3, 551.6e3])
        frames = [P.build_frame(P.MSG_SETPOINT, i, sp) for i in range(100)]
    else:
        frames = [P.build_frame(0x55, i) for i in range(100)]  # unknown type
    return b"".join(frames)


@pytest.mark.parametrize("kind", ["hello", "setpoint", "unknown"])
def test_a_burst_of_frames_that_need_replies_never_overruns_the_tick(sim, kind):
    # 100 valid frames back to back, each asking for an answer (INFO or ACK)
    sim.set_pressures([689.4e3, 413e3, 551.6e3])  # paper, Figs. 15-18
    sim.advance(0.3)
    sim.request(P.MSG_RESET)  # clears the largest tick load seen so far
    sim.set_pressures([689.4e3, 413e3, 551.6e3])
    sim.advance(0.02)
    sim.auto_heartbeat = False  # nothing else from the host while we count
    before, stats0 = sim.link.latest, sim.link.stats()
    sim.link.send_raw(_burst(kind))
    sim.advance(0.2)
    t, stats = sim.link.latest, sim.link.stats()
    assert "overrun" not in t.flags and t.tick_load_max_pct < 100
    # every frame that arrived whole was handled, and answered or counted as dropped
    arrived = t.rx_ok - before.rx_ok
    replies = (stats.rx_frames - stats0.rx_frames) - (stats.telemetry_frames -
                                                      stats0.telemetry_frames)
    assert replies + (t.tx_dropped - before.tx_dropped) == arrived
    assert replies >= 8  # FW_REPLY_QUEUE answers at least
    # what the ring could not take in is counted as damaged frames, never lost silently
    damaged = (t.rx_crc_errors + t.rx_frame_errors) - (before.rx_crc_errors +
                                                       before.rx_frame_errors)
    assert arrived <= 100 and (arrived == 100 or damaged >= 1)
    # and the device still regulates and answers
    sim.auto_heartbeat = True
    sim.set_pressures([689.4e3, 413e3, 551.6e3])
    sim.advance(0.1)
    assert sim.plant.muscle_pa[0] == pytest.approx(689.4e3, rel=0.02)
    assert sim.request(P.MSG_CONFIG, P.encode_config(10)).result == P.ACK_OK


def test_step_to_689_kpa_meets_the_targets(sim):
    r = hil.run_step(sim, "R", 689.4e3)
    assert r.trace_source == "plant" and len(r.time_s) == 1000
    assert r.settled
    assert r.overshoot_pct <= 5.0
    assert r.steady_state_error_pa <= 3e3
    assert r.settling_time_s <= 0.300
    assert 0 < r.rise_time_s < r.settling_time_s
    assert r.cpu_load <= 0.30


@pytest.mark.parametrize("muscle, p0, p1", [
    ("G", 0.0, 551.6e3),      # Fig. 16
    ("B", 0.0, 827e3),        # the maximum (Fig. 20)
    ("G", 0.0, 137e3),        # the smallest working pressure (abstract)
    ("R", 689.4e3, 413e3),    # Fig. 18's second pressure, stepping down
])
def test_other_steps_settle_without_much_overshoot(sim, muscle, p0, p1):
    r = hil.run_step(sim, muscle, p1, from_pa=p0, duration_s=0.6)
    assert r.settled and r.settling_time_s <= 0.300
    assert r.overshoot_pct <= 5.0
    assert r.steady_state_error_pa <= 3e3


def test_ramp_is_tracked(sim):
    # 0 -> 600 kPa in 1 s, a set-point every 10 ms (a teleoperation rate)
    sim.trace.clear()
    t0 = sim.time_s
    for k in range(100):
        sim.set_pressures([600e3 * (k + 1) / 100, 0, 0])
        sim.advance(0.01)
    sim.advance(0.2)
    t, p, _, _ = sim.trace.arrays()
    t = t - t0
    ramp = np.clip(600e3 * t, 0, 600e3)
    during = (t > 0.1) & (t < 1.0)
    # lag behind the ramp of at most one 10 ms set-point step plus 1 % of it
    assert np.max(np.abs(p[during, 0] - ramp[during])) <= 6e3 + 0.01 * 600e3
    assert abs(p[-1, 0] - 600e3) <= 3e3


def test_the_firmware_measures_what_the_plant_holds(sim):
    # transducer -> millivolts -> simavr ADC -> code_to_dkpa: within one ADC
    # step (1034.2 kPa * 5 V / 4 V / 1024 = 1.26 kPa) plus the 1 mV noise
    sim.set_pressures([500e3, 250e3, 0])
    sim.plant.stick_volts[:] = [1.0, 4.0]
    sim.advance(0.5)
    measured = sim.link.latest.measured_pa
    np.testing.assert_allclose(measured, sim.plant.muscle_pa, atol=1.26e3 + 0.6e3)
    # the thumb-stick axes: floor(V * 1024 / 5 V) (ATmega2560 datasheet), and
    # in the paper's units (sec. 5.2: -512..+512 about the centre)
    assert sim.link.latest.stick == (204, 819)
    assert sim.stick() == (204 - 512, 819 - 512)


def test_watchdog_vents_within_250_ms_and_below_20_kpa_within_1_s(sim):
    r = hil.run_watchdog(sim, 689.4e3)
    assert np.all(r.start_pa > 600e3)
    # no earlier than the 240 ms heartbeat timeout, no later than 250 ms
    assert 0.239 <= r.vent_started_s <= 0.250
    assert r.below_20kpa_s <= 1.0
    assert np.all(r.final_pa < 20e3)
    assert "watchdog" in r.faults
    # latched: set-points are refused until a reset
    ack = sim.request(P.MSG_SETPOINT, P.encode_setpoints([300e3, 0, 0]))
    assert ack.result == P.ACK_REFUSED
    sim.auto_heartbeat = True
    sim.reset()
    sim.set_pressures([300e3, 0, 0])
    sim.advance(0.4)
    assert sim.plant.muscle_pa[0] == pytest.approx(300e3, abs=3e3)


def test_overpressure_trips_and_vents(sim):
    r = hil.run_fault(sim, "overpressure")
    assert r.vented and "overpressure" in r.faults and "overpressure_R" in r.faults
    assert r.peak_pa > 900e3  # FW_OVERPRESSURE_DKPA
    assert r.reaction_s < 0.2
    np.testing.assert_array_equal(r.setpoints_pa, 0.0)


def test_a_stuck_fill_valve_alone_is_held_by_the_bleed_valve(sim):
    sim.set_pressures([689.4e3, 0, 0])
    sim.advance(0.4)
    sim.plant.faults.fill_stuck[0] = 1.0
    sim.advance(0.6)
    assert sim.plant.muscle_pa[0] == pytest.approx(689.4e3, rel=0.02)
    assert not sim.read().faults
    assert sim.link.latest.bleed[0] > 0.1  # the PID bleeds against the stuck valve


def test_open_transducer_wire_vents_within_a_few_ms(sim):
    r = hil.run_fault(sim, "sensor")
    assert r.vented and "sensor_R" in r.faults
    # the open wire reaches the ADC at the next 1 ms exchange, FW_SENSOR_TICKS
    # = 3 samples span 2 ms more, and the vent shows in the duties up to 2 ms
    # after the third sample (sampling, tick, next exchange): at most 5 ms
    assert r.reaction_s <= 0.005 + 1e-9
    assert np.all(r.final_pa < 20e3)


def test_garbage_is_counted_and_changes_nothing(sim):
    r = hil.run_fault(sim, "garbage")
    assert not r.vented and not r.faults
    np.testing.assert_allclose(r.setpoints_pa, [689.4e3, 0, 0])
    assert r.final_pa[0] == pytest.approx(689.4e3, rel=0.02)
    # hil._garbage: 1 bit flip (CRC); random bytes, truncated, oversized
    # (framing); unknown type and short payload (message)
    assert r.counters["rx_crc_errors"] >= 1
    assert r.counters["rx_frame_errors"] >= 2
    assert r.counters["rx_msg_errors"] == 2


def test_estop_vents_and_latches(sim):
    r = hil.run_fault(sim, "estop")
    assert r.vented and "estop" in r.faults and r.reaction_s <= 0.005
    assert np.all(r.final_pa < 20e3)
    assert sim.read().estop


def test_no_setpoint_above_827_kpa_is_ever_accepted(sim):
    rng = np.random.default_rng(11)
    accepted = []
    for _ in range(30):
        raw = rng.integers(0, 0xFFFF, 3)
        ack = sim.request(P.MSG_SETPOINT, struct.pack("<3H", *raw.tolist()))
        assert ack.result in (P.ACK_OK, P.ACK_CLAMPED)
        accepted.append(ack.accepted_pa)
        sim.advance(0.01)
    assert np.max(accepted) <= MAX_PA
    assert all(np.max(t.setpoints_pa) <= MAX_PA for t in sim.link.history)
    _, p, _, _ = sim.trace.arrays()
    assert p.max() < 900e3  # never reached the trip level either
    # and through the back-end interface, the host clamps first
    assert np.max(sim.set_pressures([2000e3, 900e3, 828e3])) == MAX_PA


@pytest.mark.parametrize("kp, ki, kd", [
    (256, 512, 1536),  # FW_KP_MAX, FW_KI_MAX, FW_KD_MAX
    (256, 0, 0),       # all proportional: 845.6 kPa before the pressure ceiling
    (26, 512, 0),      # FW_KP_MIN, mostly integral
    (102, 197, 384),   # the defaults: 829 kPa before the ceiling
])
def test_no_gains_the_firmware_accepts_take_a_step_to_827_kpa_past_it(sim, kp, ki, kd):
    ack = sim.request(P.MSG_GAINS, struct.pack("<BiiiH", 0xFF, kp, ki, kd, 10))
    assert ack.result == P.ACK_OK
    sim.set_pressures([0, 0, 0])
    sim.advance(0.2)
    sim.trace.clear()
    sim.set_pressures([MAX_PA] * 3)
    sim.advance(0.8)
    _, p, _, _ = sim.trace.arrays()
    assert p.max() <= MAX_PA  # the true pressure, every millisecond
    # and close to it: the ceiling holds 4 kPa below the limit (FW_CEILING_MARGIN_DKPA)
    assert np.all(p[-1] > MAX_PA - 10e3)


def test_gains_outside_the_limits_are_refused(sim):
    # the 16-bit maxima took a step to 827 kPa to 911.5 kPa (kp 0, ki 32767: pure integral)
    for gains in ((0, 32767, 0), (32767, 0, 0), (102, 197, 1537), (25, 197, 384)):
        ack = sim.request(P.MSG_GAINS, struct.pack("<BiiiH", 0xFF, *gains, 10))
        assert ack.result == P.ACK_BAD_PAYLOAD, gains


def test_lockstep_runs_are_deterministic():
    from softcath.hardware.simavr import SimavrBackend

    traces = []
    for _ in range(2):
        with SimavrBackend(PAPER_PROTOTYPE) as b:
            traces.append(hil.run_step(b, "G", 413e3, duration_s=0.3).pressure_pa)
    np.testing.assert_array_equal(traces[0], traces[1])


def test_the_avr_watchdog_resets_a_hung_loop():
    from softcath.hardware.simavr import SimavrBackend

    # softcath_test.elf hangs its main loop on frame type 0x7E (FW_TEST_HOOKS)
    with SimavrBackend(PAPER_PROTOTYPE, elf=str(artifact("test_elf"))) as b:
        b.set_pressures([500e3, 0, 0])
        b.advance(0.3)
        assert b.last_state.resets == 0
        b.trace.clear()
        t0 = b.time_s
        b.link.send(0x7E)
        b.advance(0.3)
        assert b.last_state.resets == 1
        t, p, fill, bleed = b.trace.arrays()
        # WDTO_60MS is 8192 cycles of the 128 kHz oscillator = 64 ms; after the
        # reset the firmware boots vented (no host yet)
        vent = np.nonzero(np.all(bleed >= 0.99, axis=1))[0]
        assert 0.060 <= t[vent[0]] - t0 <= 0.080
        assert np.all(p[-1] < 20e3)
        # the rebooted firmware waits for the host, then says why it rebooted
        b.link.send(P.MSG_HELLO)
        b.advance(0.03)
        assert "wdt_reset" in b.link.latest.flags and "wdt_reset" in b.read().faults
        b.request(P.MSG_RESET)
        b.advance(0.02)
        assert "wdt_reset" not in b.link.latest.flags


def test_paced_backend_from_open_backend():
    b = open_backend("simavr", PAPER_PROTOTYPE)
    try:
        b.set_pressures([300e3, 0, 0])
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not b.read().measured_pa[0] >= 250e3:
            b.heartbeat()
            time.sleep(0.02)
        state = b.read()
        assert state.measured_pa[0] >= 250e3 and state.link_ok
        assert b.time_s > 0.0  # simulated time ran by itself
    finally:
        b.close()


def test_cli_step_json(capsys):
    assert main(["hil", "step", "--muscle", "R", "--to-kpa", "689.4", "--json",
                 "--duration-ms", "400"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("backend", "rise_time_ms", "overshoot_pct", "settling_time_ms",
                "steady_state_error_kpa", "trace"):
        assert key in data
    assert data["backend"] == "simavr"
    assert len(data["trace"]["time_ms"]) == len(data["trace"]["pressure_kpa"]) == 400


def test_cli_watchdog_and_fault_json(capsys, tmp_path):
    assert main(["hil", "watchdog", "--json", "--plot", str(tmp_path / "w.png")]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["vent_started_ms"] <= 250 and "watchdog" in data["fault"]
    assert (tmp_path / "w.png").stat().st_size > 1000
    assert main(["hil", "fault", "--kind", "sensor", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["vented"] and "sensor_R" in data["fault"]


def test_cli_refuses_unsafe_or_unknown_input(capsys):
    assert main(["hil", "step", "--to-kpa", "900"]) == 2
    err = capsys.readouterr().err
    assert "--to-kpa = 900 kPa" in err and "827" in err and err.count("\n") == 1
    assert main(["hil", "watchdog", "--backend", "sim"]) == 2
    assert main(["hil", "step", "--backend", "nope"]) == 2


# -- the E-stop as a state, and a heartbeat that only a live control loop gives

VENT_WITHIN_S = 0.300   # targets for both fault kinds: vent within 300 ms of the fault,
FINAL_BELOW_PA = 20e3   # and every muscle below 20 kPa 1 s after it


def test_estop_noise_an_estop_with_a_corrupted_first_frame_still_vents(sim):
    r = hil.run_fault(sim, "estop-noise")  # raised after 0.5 s, and never vented, before
    assert r.vented and r.reaction_s <= VENT_WITHIN_S
    assert np.all(r.final_pa < FINAL_BELOW_PA)
    assert "estop" in r.faults and "estop_unconfirmed" not in r.faults
    assert r.counters["rx_crc_errors"] >= 1 and r.counters["estop_frames"] >= 2
    # and it stays asserted: the firmware is reset behind the host's back ...
    sim.link.send(P.MSG_RESET)
    sim.advance(0.1)
    # ... and the back-end, seeing it in the telemetry, E-stops it again
    assert sim.vent_confirmed() and sim.read().estop
    assert np.all(sim.plant.muscle_pa < FINAL_BELOW_PA)


def test_cli_estop_noise_and_host_stall_json(capsys):
    for kind in ("estop-noise", "host-stall"):
        assert main(["hil", "fault", "--kind", kind, "--json"]) == 0
        data = json.loads(capsys.readouterr().out)
        assert data["kind"] == kind and data["vented"]
        assert data["vent_started_ms"] <= VENT_WITHIN_S * 1e3
        assert len(data["final_kpa"]) == 3 and max(data["final_kpa"]) < FINAL_BELOW_PA / 1e3
    # host-stall: the firmware's own watchdog, no earlier than its 240 ms
    # (FW_HEARTBEAT_TIMEOUT_MS) after the loop's last frame
    assert data["vent_started_ms"] >= 239 and "watchdog" in data["fault"]


def test_a_stalled_control_loop_lets_the_firmware_vent():
    """The real ControlLoop on the paced co-simulation; its thread blocks in a tick."""
    from softcath.control import ControlLoop
    from softcath.hardware.simavr import SimavrBackend

    backend = SimavrBackend(PAPER_PROTOTYPE, lockstep=False, record=True)
    stall, release, stalled_at, ticks = threading.Event(), threading.Event(), [], []

    def on_step(rec):
        ticks.append(rec)
        if stall.is_set() and not release.is_set():
            stalled_at.append(backend.time_s)
            release.wait()  # stuck here: the process, the back-end and the link live on

    loop = ControlLoop(PAPER_PROTOTYPE, backend, pose="slack", on_step=on_step)
    deadline = time.monotonic() + 120.0  # guards for a busy machine, not figures

    def wait_for(pred):
        while time.monotonic() < deadline and not pred():
            time.sleep(0.02)
        return pred()

    try:
        loop.start()  # at the centre: zero set-points while the first ticks build tables
        assert wait_for(lambda: len(ticks) > 20)
        for _attempt in range(3):
            loop.set_target(0.0, 8e-3)  # well inside the workspace: a few 100 kPa
            assert wait_for(lambda: backend.plant.muscle_pa.max() >= 200e3
                            or backend.read().faults)
            if not backend.read().faults:  # the live loop alone kept the watchdog fed
                break
            # a machine this busy held the loop for 240 ms by itself, and the
            # firmware vented before the stall: start again
            loop.reset()
        else:
            pytest.fail("the loop missed the 240 ms watchdog on its own three times")
        assert backend.plant.muscle_pa.max() >= 200e3
        stall.set()
        assert wait_for(lambda: stalled_at and backend.time_s > stalled_at[0] + 1.05)
        with backend._lock:
            t, p, fill, bleed = backend.trace.arrays()
        t_stall = stalled_at[0]
        k = hil._vent_index(fill, bleed, int(np.searchsorted(t, t_stall)))
        assert k is not None and t[k] - t_stall <= VENT_WITHIN_S
        assert np.all(p[int(np.searchsorted(t, t_stall + 1.0))] < FINAL_BELOW_PA)
        assert "watchdog" in backend.read().faults
    finally:
        release.set()  # the blocked tick returns and the loop stops
        try:
            loop.stop()
        finally:
            backend.close()
