"""Hardware-in-the-loop experiments: step response, heartbeat watchdog, injected faults.

Each experiment takes a back-end and returns a result dataclass whose
:meth:`to_dict` speaks the command line's units (ms, kPa, %). On the
``simavr`` back-end (lockstep) the trace is the plant's true pressure every
simulated millisecond and faults are injected into the plant; on a real
board (``serial:PORT``) or the first-order ``sim`` back-end the trace is the
measured pressure as the back-end reports it, polled on the wall clock.

The step metrics follow the usual definitions (e.g. Ogata, *Modern Control
Engineering*, sec. 5-3): rise time from 10 % to 90 % of the step, overshoot
as the peak beyond the final value in % of the step, settling time until the
response stays within +-2 % of the step, steady-state error as the mean
distance from the target over the last 100 ms.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..design import MUSCLE_NAMES, EndEffectorDesign
from ..errors import BackendError, InputError, check_range
from ..units import KPA, MS
from . import protocol as P
from .backend import PressureBackend, open_backend

__all__ = ["StepResult", "WatchdogResult", "FaultResult", "step_metrics", "run_step",
           "run_watchdog", "run_fault", "open_hil_backend", "FAULT_KINDS", "REGULATING_KPA"]

#: Set-points that keep all three regulators busy, R G B in kPa: the pressures of the
#: paper's Figs. 15-18 (689.4 kPa = 100 psi, 413 and 551.6 kPa).
REGULATING_KPA = (689.4, 413.0, 551.6)

FAULT_KINDS = ("overpressure", "sensor", "garbage", "estop", "estop-noise", "host-stall")
#: Fault kinds that need the paced co-simulation: they are about the host's threads.
PACED_KINDS = ("host-stall",)
#: The host loop :func:`run_fault` stands in for with ``host-stall``: ControlLoop's default rate.
_HOST_LOOP_S = 0.005


def open_hil_backend(spec: str, design: EndEffectorDesign, *, paced: bool = False
                     ) -> PressureBackend:
    """``simavr`` opens the co-simulation (lockstep, or ``paced`` in real time with its
    trace recorded); anything else goes to ``open_backend``."""
    if spec == "simavr":
        from .simavr import SimavrBackend

        if paced:
            return SimavrBackend(design, lockstep=False, record=True)
        return SimavrBackend(design, lockstep=True)
    return open_backend(spec, design)


def _is_lockstep(backend) -> bool:
    return getattr(backend, "lockstep", False) and hasattr(backend, "advance")


# --------------------------------------------------------------------------- step

def step_metrics(t_s, p, p0: float, p1: float, *, band: float = 0.02,
                 tail_s: float = 0.1) -> dict[str, float | bool]:
    """Rise, overshoot, settling and steady-state error of a step from ``p0`` to ``p1``.

    ``t_s`` are sample times measured from the step, ``p`` the response (any
    unit, the same as ``p0``, ``p1``). Crossing times are interpolated
    linearly between samples. ``settled`` is False when the response is
    still outside the band at the last sample (``settling_s`` is then NaN).
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(p, dtype=float)
    if t.shape != y.shape or t.ndim != 1 or t.size < 2:
        raise InputError("step_metrics needs two 1-D arrays of equal length >= 2")
    span = p1 - p0
    if span == 0:
        raise InputError("step_metrics needs a step: from and to are equal")
    x = (y - p0) / span  # normalised: 0 before, 1 at the target

    def crossing(level: float) -> float:
        idx = np.nonzero(x >= level)[0]
        if idx.size == 0:
            return math.nan
        i = int(idx[0])
        if i == 0:
            return float(t[0])
        x0, x1 = x[i - 1], x[i]
        return float(t[i - 1] + (level - x0) / (x1 - x0) * (t[i] - t[i - 1]))

    rise = crossing(0.9) - crossing(0.1)
    overshoot = max(0.0, float(x.max()) - 1.0) * 100.0
    outside = np.nonzero(np.abs(x - 1.0) > band)[0]
    if outside.size == 0:
        settling, settled = float(t[0]), True
    elif outside[-1] == x.size - 1:
        settling, settled = math.nan, False
    else:
        settling, settled = float(t[outside[-1] + 1]), True
    tail = y[t >= t[-1] - tail_s]
    sse = abs(float(tail.mean()) - p1)
    return {"rise_s": rise, "overshoot_pct": overshoot, "settling_s": settling,
            "settled": settled, "steady_state_error": sse}


@dataclass
class StepResult:
    """A step response and its metrics (SI inside; :meth:`to_dict` in ms and kPa)."""

    backend: str
    muscle: str
    from_pa: float
    to_pa: float
    time_s: np.ndarray
    pressure_pa: np.ndarray
    trace_source: str
    rise_time_s: float
    overshoot_pct: float
    settling_time_s: float
    settled: bool
    steady_state_error_pa: float
    cpu_load: float | None = None

    def to_dict(self, *, trace: bool = True) -> dict:
        out = {
            "backend": self.backend, "muscle": self.muscle,
            "from_kpa": self.from_pa / KPA, "to_kpa": self.to_pa / KPA,
            "rise_time_ms": self.rise_time_s / MS, "overshoot_pct": self.overshoot_pct,
            "settling_time_ms": self.settling_time_s / MS, "settled": self.settled,
            "steady_state_error_kpa": self.steady_state_error_pa / KPA,
            "peak_kpa": float(np.max(self.pressure_pa)) / KPA,
            "trace_source": self.trace_source,
            "cpu_load_pct": None if self.cpu_load is None else self.cpu_load * 100.0,
        }
        if trace:
            out["trace"] = {"time_ms": (self.time_s / MS).round(3).tolist(),
                            "pressure_kpa": (self.pressure_pa / KPA).round(3).tolist()}
        return out


def _muscle_index(design: EndEffectorDesign, muscle: str) -> int:
    return design.muscle_index(muscle)


def run_step(backend: PressureBackend, muscle: str = "R", to_pa: float = 689.4 * KPA, *,
             from_pa: float = 0.0, duration_s: float = 1.0, hold_s: float = 0.3,
             poll_s: float = 0.002) -> StepResult:
    """Step one muscle from ``from_pa`` to ``to_pa`` (Pa) and measure the response."""
    design = backend.design
    i = _muscle_index(design, muscle)
    check_range("to pressure", to_pa, "kPa", 0.0, design.max_pressure, scale=1 / KPA)
    check_range("from pressure", from_pa, "kPa", 0.0, design.max_pressure, scale=1 / KPA)
    check_range("duration", duration_s, "ms", 0.05, 30.0, scale=1 / MS)
    if to_pa == from_pa:
        raise InputError("the step needs different from and to pressures (kPa)")
    start = np.zeros(3)
    start[i] = from_pa
    target = start.copy()
    target[i] = to_pa
    if _is_lockstep(backend):
        backend.set_pressures(start)
        backend.advance(hold_s)
        backend.trace.clear()
        backend.reset_load()
        t0 = backend.time_s
        backend.set_pressures(target)
        backend.advance(duration_s)
        t, p, _, _ = backend.trace.arrays()
        t = t - t0
        y = p[:, i]
        source, load = "plant", backend.cpu_load
    else:
        backend.set_pressures(start)
        _sleep_with_heartbeat(backend, hold_s)
        t_list, y_list = [], []
        t0 = time.monotonic()
        backend.set_pressures(target)
        while (now := time.monotonic() - t0) <= duration_s:
            st = backend.read()
            t_list.append(now)
            y_list.append(float(st.measured_pa[i]))
            time.sleep(poll_s)
        t, y = np.asarray(t_list), np.asarray(y_list)
        source, load = "measured", None
    m = step_metrics(t, y, from_pa, to_pa)
    return StepResult(backend.name, MUSCLE_NAMES[i], from_pa, to_pa, t, y, source,
                      m["rise_s"], m["overshoot_pct"], m["settling_s"], m["settled"],
                      m["steady_state_error"], load)


def _sleep_with_heartbeat(backend: PressureBackend, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        backend.heartbeat()
        time.sleep(min(0.05, max(0.0, end - time.monotonic())))


# --------------------------------------------------------------------------- watchdog

@dataclass
class WatchdogResult:
    """What happened after the host went silent."""

    backend: str
    start_pa: np.ndarray
    vent_started_s: float          # after the host's last frame
    below_20kpa_s: float           # after the host's last frame; NaN if never
    final_pa: np.ndarray           # 1 s after the vent started
    faults: tuple[str, ...]
    flags: tuple[str, ...]
    time_s: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    pressure_pa: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 3)))

    def to_dict(self, *, trace: bool = False) -> dict:
        out = {"backend": self.backend, "start_kpa": (self.start_pa / KPA).tolist(),
               "vent_started_ms": self.vent_started_s / MS,
               "below_20kpa_ms": self.below_20kpa_s / MS,
               "final_kpa": (self.final_pa / KPA).tolist(),
               "final_max_kpa": float(np.max(self.final_pa)) / KPA,
               "fault": list(self.faults), "flags": list(self.flags)}
        if trace:
            out["trace"] = {"time_ms": (self.time_s / MS).round(3).tolist(),
                            "pressure_kpa": (self.pressure_pa / KPA).round(3).tolist()}
        return out


def _require_lockstep(backend, what: str) -> None:
    if not _is_lockstep(backend):
        raise InputError(f"{what} needs the simavr back-end (--backend simavr): it injects "
                         f"the fault into the simulated plant, or stops the host on cue")


def _vent_index(fill: np.ndarray, bleed: np.ndarray, after: int) -> int | None:
    vented = np.all(bleed >= 0.99, axis=1) & np.all(fill <= 0.001, axis=1)
    idx = np.nonzero(vented[after:])[0]
    return None if idx.size == 0 else after + int(idx[0])


def run_watchdog(backend, pressure_pa: float = 689.4 * KPA, *, hold_s: float = 0.5,
                 observe_s: float = 1.5) -> WatchdogResult:
    """Pressurise every muscle, stop the heartbeat, and time the firmware's vent."""
    _require_lockstep(backend, "the watchdog test")
    check_range("pressure", pressure_pa, "kPa", 0.0, backend.design.max_pressure, scale=1 / KPA)
    backend.set_pressures(np.full(3, pressure_pa))
    backend.advance(hold_s)
    start = backend.plant.muscle_pa.copy()
    backend.trace.clear()
    backend.auto_heartbeat = False
    try:
        backend.advance(observe_s)
    finally:
        t_last = backend.last_host_tx_s
        t, p, fill, bleed = backend.trace.arrays()
        state = backend.read()
        flags = backend.link.latest.flags if backend.link.latest else ()
    after = int(np.searchsorted(t, t_last))
    k = _vent_index(fill, bleed, after)
    if k is None:
        vent, below, final = math.nan, math.nan, p[-1]
    else:
        vent = float(t[k] - t_last)
        low = np.nonzero(np.max(p[k:], axis=1) < 20 * KPA)[0]
        below = math.nan if low.size == 0 else float(t[k + int(low[0])] - t_last)
        j = min(len(t) - 1, int(np.searchsorted(t, t[k] + 1.0)))
        final = p[j]
    return WatchdogResult(backend.name, start, vent, below, final, state.faults, flags,
                          t - t_last, p)


# --------------------------------------------------------------------------- faults

@dataclass
class FaultResult:
    """What the firmware did about one injected fault."""

    backend: str
    kind: str
    injected: str
    vented: bool
    reaction_s: float              # from injection to the vent; NaN if none
    peak_pa: float
    final_pa: np.ndarray
    faults: tuple[str, ...]
    flags: tuple[str, ...]
    setpoints_pa: np.ndarray
    counters: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"backend": self.backend, "kind": self.kind, "injected": self.injected,
                "vented": self.vented, "reaction_ms": self.reaction_s / MS,
                "vent_started_ms": self.reaction_s / MS,
                "peak_kpa": self.peak_pa / KPA, "final_kpa": (self.final_pa / KPA).tolist(),
                "fault": list(self.faults), "flags": list(self.flags),
                "setpoints_kpa": (self.setpoints_pa / KPA).tolist(),
                "counters": self.counters}


def _counters(t: P.Telemetry | None) -> dict:
    if t is None:
        return {}
    return {"rx_ok": t.rx_ok, "rx_crc_errors": t.rx_crc_errors,
            "rx_frame_errors": t.rx_frame_errors, "rx_msg_errors": t.rx_msg_errors}


def _garbage(seed: int = 7) -> list[bytes]:
    """Noise and damaged frames that must change nothing: each ends with a delimiter."""
    rng = np.random.default_rng(seed)
    bad_sp = bytearray(P.build_frame(P.MSG_SETPOINT, 200, P.encode_setpoints([800 * KPA] * 3)))
    bad_sp[3] ^= 0x04  # one flipped bit in the payload
    truncated = P.build_frame(P.MSG_SETPOINT, 201, P.encode_setpoints([800 * KPA] * 3))[:5]
    return [bytes(rng.integers(1, 256, 40, dtype=np.uint8)) + b"\x00",
            bytes(bad_sp), truncated + b"\x00", b"\x11" * 300 + b"\x00",
            P.build_frame(0x55, 202, b"\x01\x02"),                       # unknown type
            P.build_frame(P.MSG_SETPOINT, 203, b"\x10\x27")]             # short payload


def run_fault(backend, kind: str, *, pressure_pa: float = 689.4 * KPA, hold_s: float = 0.4,
              observe_s: float = 1.0, muscle: str = "R") -> FaultResult:
    """Inject one fault (one of :data:`FAULT_KINDS`) and report what the firmware did.

    ``estop-noise`` and ``host-stall`` pressurise every muscle (the E-stop must
    vent them all); the others only ``muscle``. ``final_pa`` is the plant
    ``observe_s`` after the fault; ``reaction_s`` runs from the fault to the
    first period with every fill valve shut and every bleed valve open.
    """
    if kind not in FAULT_KINDS:
        raise InputError(f"unknown fault kind {kind!r}; choose one of {', '.join(FAULT_KINDS)}")
    if kind in PACED_KINDS:
        return _run_host_stall(backend, pressure_pa, hold_s, observe_s)
    _require_lockstep(backend, f"the {kind} fault test")
    i = _muscle_index(backend.design, muscle)
    check_range("pressure", pressure_pa, "kPa", 0.0, backend.design.max_pressure, scale=1 / KPA)
    target = np.zeros(3)
    target[i] = pressure_pa
    if kind == "estop-noise":
        target[:] = pressure_pa
    backend.set_pressures(target)
    backend.advance(hold_s)
    before = _counters(backend.link.latest)
    backend.trace.clear()
    t_inject = backend.time_s
    plant = backend.plant
    if kind == "overpressure":
        # A stuck fill valve alone is no over-pressure: the PID opens the
        # bleed valve against it and holds the set-point (checked in the
        # tests). With the bleed path blocked too, the line climbs to the
        # reservoir's pressure, above the trip level.
        plant.faults.fill_stuck[i] = 1.0
        plant.faults.bleed_limit[i] = 0.0
        injected = (f"fill valve of {MUSCLE_NAMES[i]} stuck fully open and its bleed "
                    "path blocked")
    elif kind == "sensor":
        plant.faults.sensor_volts[i] = 0.0
        injected = f"transducer wire of {MUSCLE_NAMES[i]} open (0 V)"
    elif kind == "garbage":
        for chunk in _garbage():
            backend.link.send_raw(chunk)
        injected = "random bytes, a bit-flipped, a truncated, an oversized, an unknown and " \
                   "a short frame"
    elif kind == "estop-noise":
        backend.link.corrupt_next(P.MSG_ESTOP)
        sent0 = backend.estop_frames
        backend.estop()
        injected = "E-stop from the host, its first frame corrupted on the wire (one bit)"
    else:
        backend.estop()
        injected = "E-stop from the host"
    backend.advance(max(backend.harness.period_s, observe_s - (backend.time_s - t_inject)))
    t, p, fill, bleed = backend.trace.arrays()
    k = _vent_index(fill, bleed, 0)
    latest = backend.link.latest
    state = backend.read()
    after = _counters(latest)
    counters = {key: after[key] - before.get(key, 0) for key in after}
    if kind == "estop-noise":
        counters["estop_frames"] = backend.estop_frames - sent0
    plant.faults.clear()
    j = min(len(t) - 1, int(np.searchsorted(t, t_inject + observe_s - 1e-9)))
    return FaultResult(backend.name, kind, injected, k is not None,
                       math.nan if k is None else float(t[k] - t_inject),
                       float(p[:, i].max()) if kind != "estop-noise" else float(p.max()),
                       p[j].copy(), state.faults, latest.flags if latest else (),
                       state.setpoints_pa, counters)


_STALL_ATTEMPTS = 3


def _pressurise_then_stall(backend, target: np.ndarray, hold_s: float):
    """Run the stand-in loop until the muscles are up, then stop it.

    Returns (simulated time of the loop's last heartbeat, frame counters then), or
    (None, None) when the firmware's watchdog had already tripped.
    """
    stall = threading.Event()
    failures: list[BaseException] = []
    # simulated time of the last heartbeat the loop sent: the firmware's watchdog
    # counts from the last frame it got, and a busy host may send it well before
    # the moment the stall is decided
    last_heartbeat_s = [math.nan]

    def host_loop() -> None:
        try:
            while not stall.wait(_HOST_LOOP_S):
                backend.set_pressures(target)
                with backend._lock:  # read before it is sent: the firmware gets it later
                    last_heartbeat_s[0] = backend.time_s
                backend.heartbeat()
        except BaseException as exc:  # reported below
            failures.append(exc)

    thread = threading.Thread(target=host_loop, name="hil-host-loop", daemon=True)
    thread.start()
    # until the muscles are up (paced: simulated time follows the wall clock)
    deadline = time.monotonic() + max(10.0, 20 * hold_s)
    start = backend.time_s
    while time.monotonic() < deadline and "watchdog" not in backend.read().faults and not (
            backend.plant.muscle_pa.min() >= 0.95 * target.min()
            and backend.time_s >= start + hold_s):
        time.sleep(0.01)
    before = _counters(backend.link.latest)
    with backend._lock:  # between two exchanges: the trace and the clock agree
        stall.set()
        early = "watchdog" in backend.read().faults
    thread.join()
    if failures:
        raise failures[0]
    if early:
        return None, None
    if not math.isfinite(last_heartbeat_s[0]):
        raise BackendError("the host-stall stand-in loop sent no heartbeat before the stall")
    return last_heartbeat_s[0], before


def _run_host_stall(backend, pressure_pa: float, hold_s: float, observe_s: float
                    ) -> FaultResult:
    """The host's control loop stops ticking; its process, back-end and link stay up.

    A thread stands in for the loop (what ``softcath.control.ControlLoop``
    sends each tick: the set-points, then ``heartbeat()``, every 5 ms) and
    then stops, as a loop stuck in a slow call or a deadlock would. The
    back-end is the paced co-simulation, so every thread it runs keeps
    running; only the loop's calls end.
    """
    if not (getattr(backend, "lockstep", True) is False and hasattr(backend, "trace")
            and backend.record):
        raise InputError("the host-stall fault test needs the paced simavr back-end with its "
                         "trace (--backend simavr): it stops a host thread in real time")
    check_range("pressure", pressure_pa, "kPa", 0.0, backend.design.max_pressure, scale=1 / KPA)
    target = np.full(3, float(pressure_pa))
    for _attempt in range(_STALL_ATTEMPTS):
        t_fault, before = _pressurise_then_stall(backend, target, hold_s)
        if t_fault is not None:
            break
        # the stand-in loop missed 240 ms by itself (a busy machine) and the
        # firmware vented before the stall: the figure would mean nothing
        backend.reset()
    else:
        raise BackendError(f"the host loop stalled on its own before the test stopped it, "
                           f"{_STALL_ATTEMPTS} times (the firmware's watchdog vented first): "
                           "the machine is too busy")
    end = time.monotonic() + 10.0 * observe_s + 5.0
    while backend.time_s < t_fault + observe_s + 0.01 and time.monotonic() < end:
        time.sleep(0.01)
    backend.check()
    with backend._lock:
        t, p, fill, bleed = backend.trace.arrays()
    after_fault = int(np.searchsorted(t, t_fault))
    k = _vent_index(fill, bleed, after_fault)
    j = min(len(t) - 1, int(np.searchsorted(t, t_fault + observe_s - 1e-9)))
    latest = backend.link.latest
    state = backend.read()
    after = _counters(latest)
    counters = {key: after[key] - before.get(key, 0) for key in after}
    return FaultResult(backend.name, "host-stall",
                       "the host's control loop stopped ticking (process, back-end and link up)",
                       k is not None, math.nan if k is None else float(t[k] - t_fault),
                       float(p[after_fault:].max()), p[j].copy(), state.faults,
                       latest.flags if latest else (), state.setpoints_pa, counters)
