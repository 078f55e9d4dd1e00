"""``softcath doctor``: the bring-up check of a board, before a muscle is pressurised for real.

Every check works through the firmware's own protocol and telemetry, so it
runs the same on a board (``serial:PORT``) and on the simulated one
(``simavr``, lockstep), where :data:`WIRING_FAULTS` can break the plant's
wiring on purpose. In order:

1. **handshake**: protocol and firmware version, link rate, limits (INFO).
2. **transducer at rest**, each: vented, the reading's offset from
   atmospheric and its noise (rms); an unplugged transducer reads ~-129 kPa.
3. **valve response**, each muscle: a short fill pulse (a set-point of
   150 kPa for 60 ms) must raise *that* muscle's transducer and no other, and
   its bleed valve must then vent it; a rise on another muscle names
   swapped wires.
4. **leak**: all three held at 300 kPa, then both valves of each shut (dead
   band 100 %) for 0.5 s; the decay rate must stay under
   :data:`LEAK_LIMIT_KPA_S`.
5. **watchdog**: heartbeats stopped with 200 kPa in every muscle; the firmware
   must vent within 300 ms of the host's last frame.
6. **over-pressure trip**, each muscle: the trip lowered to 150 kPa (well
   below the reservoir's 827 kPa and the working set-points) and a set-point
   of 250 kPa: the firmware must trip and vent before the line reaches it.

Each :class:`Check` has a name, a verdict, its figure and, on failure, what to
look at (pins from the pin table, ``softcath.hardware.pins``). Thresholds are
bring-up limits chosen for this rig, not catalogue figures; each is named below.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from ..design import MUSCLE_NAMES
from ..errors import BackendError, InputError
from ..units import KPA, MS
from . import protocol as P
from .plant import DM3_S_BAR

__all__ = ["Check", "DoctorReport", "run_doctor", "inject_wiring_fault", "WIRING_FAULTS",
           "OFFSET_LIMIT_KPA", "NOISE_LIMIT_KPA", "LEAK_LIMIT_KPA_S", "WATCHDOG_LIMIT_MS"]

#: At rest a transducer may read this far from 0 kPa gauge (about 1.5 % of its
#: 1034 kPa span; beyond it, calibrate the offset or look for a blocked vent).
OFFSET_LIMIT_KPA = 15.0
#: rms noise at rest (two ADC steps of 1.01 kPa).
NOISE_LIMIT_KPA = 2.0
#: A fill pulse must raise its own line at least this much, and no other more
#: than OTHER_RISE_LIMIT_KPA.
PULSE_RISE_MIN_KPA = 30.0
OTHER_RISE_LIMIT_KPA = 10.0
#: With both valves shut, a sealed line at 300 kPa may lose this much per second.
LEAK_LIMIT_KPA_S = 5.0
#: The issue's bound for the firmware's heartbeat watchdog (its own is 240 ms).
WATCHDOG_LIMIT_MS = 300.0
#: The lowered trip for the test, and the set-point that must not be reached.
TRIP_TEST_KPA = 150.0
TRIP_SETPOINT_KPA = 250.0

#: Wiring faults the simulated plant can be given (``--fault``), each with what it does.
WIRING_FAULTS = {
    "swap-fill": "fill valve wires of R and G swapped",
    "swap-bleed": "bleed valve wires of G and B swapped",
    "unplugged": "transducer of G unplugged (0 V)",
    "leak": "muscle B leaking (sonic conductance 0.0002 dm^3/(s bar) to the atmosphere)",
}


def inject_wiring_fault(plant, kind: str) -> str:
    """Break ``plant``'s wiring as ``kind`` (:data:`WIRING_FAULTS`); returns what was done."""
    if kind not in WIRING_FAULTS:
        raise InputError(f"unknown wiring fault {kind!r}; choose one of "
                         f"{', '.join(WIRING_FAULTS)}")
    f = plant.faults
    if kind == "swap-fill":
        f.swap_fill(0, 1)
    elif kind == "swap-bleed":
        f.swap_bleed(1, 2)
    elif kind == "unplugged":
        f.sensor_volts[1] = 0.0
    else:
        f.leak[2] = 0.0002 * DM3_S_BAR
    return WIRING_FAULTS[kind]


@dataclass
class Check:
    """One bring-up check: ``verdict`` is ``pass``, ``fail`` or ``skip``."""

    name: str
    verdict: str
    figure: str
    values: dict = field(default_factory=dict)
    look_at: str = ""

    @property
    def ok(self) -> bool:
        return self.verdict != "fail"


@dataclass
class DoctorReport:
    backend: str
    checks: list[Check]
    injected: str | None = None

    @property
    def passed(self) -> bool:
        return all(c.ok for c in self.checks)

    def failed(self) -> list[Check]:
        return [c for c in self.checks if not c.ok]

    def to_dict(self) -> dict:
        return {"backend": self.backend, "passed": self.passed, "injected": self.injected,
                "checks": [asdict(c) for c in self.checks]}


# --------------------------------------------------------------------------- helpers

def _pins():
    from .pins import pin_table

    return pin_table()


def _pin(kind: str, muscle: int) -> str:
    for v in _pins().valves:
        if v.kind == kind and v.muscle == muscle:
            return v.arduino
    return "?"


def _analog_pin(muscle: int) -> str:
    return _pins().analog[muscle].arduino


class _Session:
    """Waiting and reading telemetry the same way on a lockstep simulation and a board."""

    def __init__(self, backend) -> None:
        self.b = backend
        self.lockstep = bool(getattr(backend, "lockstep", False)) and hasattr(backend, "advance")

    def wait(self, seconds: float, *, beat: bool = True) -> None:
        """Let ``seconds`` pass; on a board, keep the watchdog fed (unless ``beat`` is off)."""
        if self.lockstep:
            self.b.auto_heartbeat = beat
            self.b.advance(seconds)
            return
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            if beat:
                self.b.heartbeat()
            time.sleep(min(0.05, left))

    def tick(self) -> int:
        t = self.b.link.latest
        return -1 if t is None else t.tick_ms

    def frames(self, after_tick: int) -> list[P.Telemetry]:
        return [t for t in list(self.b.link.history) if t.tick_ms > after_tick]

    def pressures(self, after_tick: int) -> tuple[np.ndarray, np.ndarray]:
        fr = self.frames(after_tick)
        if not fr:
            raise BackendError("no telemetry from the firmware during the check")
        return (np.array([t.tick_ms for t in fr]) * MS,
                np.array([t.measured_pa for t in fr]) / KPA)

    def fresh(self) -> None:
        """Vent every line through the E-stop (every bleed output open, whatever the
        wiring), then clear it and the latched faults: each check starts from the
        atmosphere, and a fault found by one does not leak into the next."""
        self.b.reset()
        self.b.estop()
        self.wait(0.25)
        self.b.reset()
        self.b.set_pressures(np.zeros(3))
        self.wait(0.02)


def _per_muscle(values, digits: int) -> dict[str, float]:
    return {m: round(float(v), digits) for m, v in zip(MUSCLE_NAMES, values, strict=True)}


# --------------------------------------------------------------------------- checks

def _handshake(s: _Session) -> Check:
    info = s.b.info
    if info is None:
        return Check("handshake", "fail", "no INFO", look_at="the firmware did not answer "
                     "HELLO: flash it (softcath firmware flash --port PORT)")
    values = {"protocol": info.proto_version, "firmware": f"{info.fw_version >> 8}."
              f"{info.fw_version & 0xFF}", "baud": info.baud,
              "max_setpoint_kpa": info.max_setpoint_pa / KPA,
              "trip_kpa": info.overpressure_pa / KPA,
              "heartbeat_timeout_ms": info.heartbeat_timeout_ms}
    figure = (f"protocol {info.proto_version}, firmware {values['firmware']}, "
              f"{info.baud} baud, trip {info.overpressure_pa / KPA:g} kPa")
    if info.proto_version != P.PROTO_VERSION:
        return Check("handshake", "fail", figure, values,
                     f"the board runs protocol {info.proto_version}, this softcath speaks "
                     f"{P.PROTO_VERSION}: flash this version's firmware")
    link_baud = getattr(s.b.link, "baudrate", info.baud)
    if not s.lockstep and link_baud != info.baud:
        return Check("handshake", "fail", figure, values,
                     f"the firmware runs at {info.baud} baud, the host opened {link_baud}: "
                     f"pass --baud {info.baud}")
    return Check("handshake", "pass", figure, values)


def _at_rest(s: _Session) -> list[Check]:
    # E-stopped: every fill valve shut and every bleed valve open, so each line
    # is at the atmosphere whatever the wiring (regulating at 0 kPa, a swapped
    # valve pair would limit-cycle and look like noise)
    s.b.reset()
    s.b.estop()
    s.wait(0.3)
    t0 = s.tick()
    s.wait(0.5)
    _, p = s.pressures(t0)
    latest = s.b.link.latest
    s.fresh()
    checks = []
    for i, name in enumerate(MUSCLE_NAMES):
        offset, noise = float(np.mean(p[:, i])), float(np.std(p[:, i]))
        vals = {"offset_kpa": offset, "noise_kpa": noise}
        fig = f"offset {offset:+.1f} kPa, noise {noise:.2f} kPa rms"
        pin = _analog_pin(i)
        sensor_fault = latest is not None and f"sensor_{name}" in latest.faults
        if sensor_fault or offset < -100.0:
            look = (f"reads {offset:.0f} kPa ({0.5 + offset / 1034.2 * 4:.2f} V): unplugged "
                    f"or open wire; check the transducer's plug on {pin}, its 5 V and ground")
            checks.append(Check(f"transducer {name} at rest", "fail", fig, vals, look))
        elif abs(offset) > OFFSET_LIMIT_KPA:
            checks.append(Check(f"transducer {name} at rest", "fail", fig, vals,
                                f"offset beyond ±{OFFSET_LIMIT_KPA:g} kPa: is the line "
                                f"vented? else calibrate the offset (docs/hardware.md)"))
        elif noise > NOISE_LIMIT_KPA:
            checks.append(Check(f"transducer {name} at rest", "fail", fig, vals,
                                f"noise above {NOISE_LIMIT_KPA:g} kPa rms: shield the cable "
                                f"to {pin}, check AVcc and the ground between the supplies"))
        else:
            checks.append(Check(f"transducer {name} at rest", "pass", fig, vals))
    return checks


def _valve(s: _Session, i: int, sensors_ok: list[bool]) -> Check:
    name = MUSCLE_NAMES[i]
    check = f"valves of {name}"
    if not sensors_ok[i]:
        return Check(check, "skip", "-", look_at=f"transducer {name} failed: fix it first")
    s.fresh()
    t0 = s.tick()
    s.wait(0.05)
    _, base = s.pressures(t0)
    base = base.mean(axis=0)
    sp = np.zeros(3)
    sp[i] = 150 * KPA
    t1 = s.tick()
    s.b.set_pressures(sp)
    s.wait(0.06)
    _, during = s.pressures(t1)
    rise = during.max(axis=0) - base
    peak = float(during[:, i].max())
    t2 = s.tick()
    s.b.set_pressures(np.zeros(3))
    s.wait(0.2)
    _, after = s.pressures(t2)
    vented = float(after[-1, i]) <= max(0.3 * peak, 10.0)
    vals = {"rise_kpa": _per_muscle(rise, 1),
            "after_bleed_kpa": float(after[-1, i])}
    fig = "rise " + ", ".join(f"{m} {r:+.0f}" for m, r in _per_muscle(rise, 1).items()) \
        + " kPa"
    others = [j for j in range(3) if j != i and sensors_ok[j]]
    risers = [j for j in others if rise[j] > OTHER_RISE_LIMIT_KPA]
    fill_pin = _pin("FILL", i)
    if rise[i] < PULSE_RISE_MIN_KPA and risers:
        j = risers[0]
        return Check(check, "fail", fig, vals,
                     f"the fill valve of {name} fills {MUSCLE_NAMES[j]}: fill valve wires "
                     f"swapped ({fill_pin} goes to {MUSCLE_NAMES[j]}'s valve, "
                     f"{_pin('FILL', j)} to {name}'s), or the tubes of {name} and "
                     f"{MUSCLE_NAMES[j]} swapped")
    if rise[i] < PULSE_RISE_MIN_KPA:
        return Check(check, "fail", fig, vals,
                     f"the fill valve of {name} does not open: its driver, the wire from "
                     f"{fill_pin}, the supply pressure, the flow-control valve")
    if risers:
        j = risers[0]
        return Check(check, "fail", fig, vals,
                     f"filling {name} also raised {MUSCLE_NAMES[j]}: lines joined, or "
                     f"{name}'s bleed wire on {MUSCLE_NAMES[j]}'s valve")
    if not vented:
        return Check(check, "fail", fig + f"; {after[-1, i]:.0f} kPa after bleeding", vals,
                     f"the bleed valve of {name} does not vent its line: the wire from "
                     f"{_pin('BLEED', i)} (swapped with another bleed valve?), its "
                     f"driver, a blocked exhaust")
    return Check(check, "pass", fig + f"; {after[-1, i]:.0f} kPa after bleeding", vals)


def _leak(s: _Session, sensors_ok: list[bool]) -> Check:
    s.fresh()
    s.b.set_pressures(np.full(3, 300 * KPA))
    s.wait(0.4)
    shut = P.Gains(0.004, 0.03, 1.5e-5, deadband=1.0)  # |u| never exceeds 100 %: valves shut
    s.b.set_gains(shut)
    try:
        s.wait(0.05)
        t0 = s.tick()
        s.wait(0.5)
        t, p = s.pressures(t0)
    finally:
        s.b.set_gains(P.Gains(0.004, 0.03, 1.5e-5, deadband=0.01))  # the firmware's defaults
    rates = np.array([-np.polyfit(t, p[:, i], 1)[0] for i in range(3)])
    held = p[0]
    vals = {"decay_kpa_s": _per_muscle(rates, 2),
            "held_kpa": _per_muscle(held, 1),
            "limit_kpa_s": LEAK_LIMIT_KPA_S}
    fig = "decay " + ", ".join(f"{m} {r:.1f}" for m, r in _per_muscle(rates, 2).items()) \
        + " kPa/s"
    bad = [i for i in range(3) if sensors_ok[i] and rates[i] > LEAK_LIMIT_KPA_S]
    if bad:
        names = ", ".join(MUSCLE_NAMES[i] for i in bad)
        return Check("leak at 300 kPa", "fail", fig, vals,
                     f"{names} loses pressure with both valves shut (limit "
                     f"{LEAK_LIMIT_KPA_S:g} kPa/s): the MPAM, its tube and fittings (soapy "
                     f"water), or a bleed valve that does not seal")
    if not all(sensors_ok):
        return Check("leak at 300 kPa", "skip" if not any(sensors_ok) else "pass", fig, vals,
                     "only the muscles with a working transducer were tested")
    return Check("leak at 300 kPa", "pass", fig, vals)


def _watchdog(s: _Session) -> Check:
    s.fresh()
    s.b.set_pressures(np.full(3, 200 * KPA))
    s.wait(0.3)
    t0 = s.tick()
    s.wait(0.5, beat=False)
    frames = s.frames(t0)
    tripped = [t for t in frames if "watchdog" in t.flags]
    if not tripped:
        return Check("watchdog", "fail", "no vent", look_at="the firmware did not vent when "
                     "the heartbeats stopped: is it softcath's firmware? (handshake)")
    first = tripped[0]
    vent_ms = float(first.since_host_ms)
    vented = bool(np.all(first.bleed >= 0.999) and np.all(first.fill <= 0.001))
    vals = {"vent_within_ms": vent_ms, "limit_ms": WATCHDOG_LIMIT_MS, "vented": vented}
    fig = f"vented {vent_ms:.0f} ms after the last heartbeat (telemetry every 10 ms)"
    if s.lockstep:
        s.b.auto_heartbeat = True
    if vent_ms > WATCHDOG_LIMIT_MS or not vented:
        return Check("watchdog", "fail", fig, vals, "the vent came late or incomplete: the "
                     "tick load (softcath hil load), the bleed valves")
    return Check("watchdog", "pass", fig, vals)


def _trip(s: _Session, i: int, sensors_ok: list[bool]) -> Check:
    name = MUSCLE_NAMES[i]
    check = f"over-pressure trip {name}"
    if not sensors_ok[i]:
        return Check(check, "skip", "-", look_at=f"transducer {name} failed: fix it first")
    s.fresh()
    ack = s.b.request(P.MSG_CONFIG, P.encode_config(10, TRIP_TEST_KPA * KPA))
    if ack.result != P.ACK_OK:
        return Check(check, "fail", f"CONFIG answered {ack.result_name}",
                     look_at="the firmware does not take a lowered trip: flash this version")
    sp = np.zeros(3)
    sp[i] = TRIP_SETPOINT_KPA * KPA
    t0 = s.tick()
    s.b.set_pressures(sp)
    s.wait(0.3)
    _, p = s.pressures(t0)
    latest = s.b.link.latest
    tripped = latest is not None and "overpressure" in latest.flags \
        and f"overpressure_{name}" in latest.faults
    peak = float(p[:, i].max())
    vals = {"trip_kpa": TRIP_TEST_KPA, "setpoint_kpa": TRIP_SETPOINT_KPA, "peak_kpa": peak,
            "final_kpa": float(p[-1, i]), "tripped": bool(tripped)}
    fig = f"trip at {TRIP_TEST_KPA:g} kPa: peak {peak:.0f} kPa, then {p[-1, i]:.0f} kPa"
    s.fresh()  # RESET restores the built-in trip
    if not tripped and peak < TRIP_TEST_KPA:
        return Check(check, "fail", fig, vals,
                     f"{name}'s line never reached the trip: it does not fill (see the "
                     f"valve check of {name})")
    if not tripped or peak >= TRIP_SETPOINT_KPA - 5.0:
        return Check(check, "fail", fig, vals,
                     f"the firmware did not trip on {name} below its set-point: the "
                     f"transducer on {_analog_pin(i)} may read another muscle's line")
    return Check(check, "pass", fig, vals)


def run_doctor(backend, *, injected: str | None = None, progress=None) -> DoctorReport:
    """Run every check on ``backend`` (a :class:`~softcath.hardware.linked.LinkedBackend`)."""
    if not hasattr(backend, "link"):
        raise InputError("the doctor talks to the firmware: use --backend simavr or "
                         "serial:PORT")
    s = _Session(backend)
    say = progress or (lambda msg: None)
    checks = [_handshake(s)]
    if not checks[0].ok:
        return DoctorReport(backend.name, checks, injected)
    say("transducers at rest")
    rest = _at_rest(s)
    checks += rest
    sensors_ok = [c.ok for c in rest]
    if not all(sensors_ok):
        # a transducer out of its band trips the firmware's sensor fault, which
        # vents every muscle: nothing can be pressurised until it is fixed
        bad = ", ".join(m for m, ok in zip(MUSCLE_NAMES, sensors_ok, strict=True) if not ok)
        why = (f"not run: with transducer {bad} failing the firmware vents every muscle "
               "(its sensor trip); fix that first")
        names = [f"valves of {m}" for m in MUSCLE_NAMES] + ["leak at 300 kPa"] + \
            [f"over-pressure trip {m}" for m in MUSCLE_NAMES]
        checks += [Check(n, "skip", "-", look_at=why) for n in names]
        say("watchdog")
        checks.append(_watchdog(s))
        s.fresh()
        return DoctorReport(backend.name, checks, injected)
    for i, name in enumerate(MUSCLE_NAMES):
        say(f"valves of {name}")
        checks.append(_valve(s, i, sensors_ok))
    say("leak")
    checks.append(_leak(s, sensors_ok))
    say("watchdog")
    checks.append(_watchdog(s))
    for i, name in enumerate(MUSCLE_NAMES):
        say(f"over-pressure trip {name}")
        checks.append(_trip(s, i, sensors_ok))
    s.fresh()
    return DoctorReport(backend.name, checks, injected)
