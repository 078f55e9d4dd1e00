"""``softcath bench --only hil``: the firmware and hardware-in-the-loop figures.

Control quality and CPU use are simulated-time figures (deterministic, the
same on any machine); the speed figures are wall-clock and depend on the
machine. docs/performance.md ("Firmware and hardware-in-the-loop") records them.
"""

from __future__ import annotations

import time

import numpy as np

from ..bench import timeit_us
from ..design import PAPER_PROTOTYPE
from ..units import KPA, MS

__all__ = ["run"]


def run() -> dict:
    from . import protocol as P
    from .hil import REGULATING_KPA, run_fault, run_step, run_watchdog
    from .plant import PneumaticPlant
    from .simavr import SimavrBackend

    out: dict = {}
    with SimavrBackend(PAPER_PROTOTYPE) as b:
        r = run_step(b, "R", 689.4 * KPA)
        out.update({
            "hil_step_rise_time_ms": r.rise_time_s / MS,
            "hil_step_overshoot_pct": r.overshoot_pct,
            "hil_step_settling_time_ms": r.settling_time_s / MS,
            "hil_step_steady_state_error_kpa": r.steady_state_error_pa / KPA,
        })
    with SimavrBackend(PAPER_PROTOTYPE) as b:
        # all three muscles regulating at pressures of the paper's Figs. 15-18
        b.set_pressures([p * KPA for p in REGULATING_KPA])
        b.advance(0.3)
        b.reset_load()
        t0 = time.perf_counter()
        b.advance(2.0)
        wall = time.perf_counter() - t0
        out["hil_cpu_load_pct"] = b.cpu_load * 100.0
        out["hil_tick_work_max_pct"] = float(b.link.latest.tick_load_max_pct)
        out["hil_lockstep_speed_x_realtime"] = 2.0 / wall
    with SimavrBackend(PAPER_PROTOTYPE) as b:
        w = run_watchdog(b)
        out["hil_watchdog_vent_ms"] = w.vent_started_s / MS
        out["hil_watchdog_below_20kpa_ms"] = w.below_20kpa_s / MS
    with SimavrBackend(PAPER_PROTOTYPE) as b:
        f = run_fault(b, "estop-noise")  # the first E-stop frame corrupted on the wire
        out["hil_estop_noise_vent_ms"] = f.reaction_s / MS
        out["hil_estop_noise_final_max_kpa"] = float(np.max(f.final_pa)) / KPA
    with SimavrBackend(PAPER_PROTOTYPE, lockstep=False, record=True) as b:
        f = run_fault(b, "host-stall")  # paced: the host loop stops, in real time
        out["hil_host_stall_vent_ms"] = f.reaction_s / MS
        out["hil_host_stall_final_max_kpa"] = float(np.max(f.final_pa)) / KPA
    with SimavrBackend(PAPER_PROTOTYPE) as b:
        # 100 valid HELLO frames back to back, each wanting an answer
        b.set_pressures([p * KPA for p in REGULATING_KPA])
        b.advance(0.3)
        b.request(P.MSG_RESET)
        b.set_pressures([p * KPA for p in REGULATING_KPA])
        b.advance(0.02)
        b.link.send_raw(b"".join(P.build_frame(P.MSG_HELLO, i) for i in range(100)))
        b.advance(0.2)
        out["hil_burst_tick_work_max_pct"] = float(b.link.latest.tick_load_max_pct)

    plant = PneumaticPlant()
    fill, bleed = np.array([0.3, 0.0, 0.1]), np.array([0.0, 0.2, 0.0])
    out["plant_step_1ms_us"] = timeit_us(lambda: plant.step(fill, bleed))
    wire = P.build_frame(P.MSG_TELEMETRY, 1, bytes(P.LEN_TELEMETRY))
    parser = P.FrameParser()
    out["protocol_parse_telemetry_us"] = timeit_us(
        lambda: P.decode_message(parser.feed(wire)[0]))
    payload = P.encode_setpoints([689.4 * KPA, 0, 0])
    out["protocol_build_setpoint_us"] = timeit_us(
        lambda: P.build_frame(P.MSG_SETPOINT, 3, payload))
    return out
