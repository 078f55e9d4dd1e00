"""The pneumatic plant of the paper's section 2, in Python: one model for every simulated back-end.

Air goes from a compressor into a 1-litre reservoir, through a flow-control
valve and a proportional fill valve into each muscle's line (the MPAM, its
tubing and the transducer port), and out through a proportional bleed valve
to the atmosphere (paper, section 2 and Fig. 2; "six solenoid valves ... in
three MPAMs"). A Honeywell transducer (0-1034 kPa) per muscle gives a
voltage that the ATmega2560's 10-bit ADC reads.

Model choices (each parameter's value and source is in :class:`PlantParams`):

- **Valve flow**: the ISO 6358 sonic-conductance model, mass flow
  ``q = C rho0 p_up sqrt(T0/T) phi(p_down/p_up)`` with ``phi = 1`` when choked
  (ratio <= critical ratio ``b``) and ``sqrt(1 - ((r - b)/(1 - b))^2)``
  when sub-sonic. Near ``r = 1`` that curve has an infinite slope; as
  ISO 6358-1:2013 does, it is replaced there by a straight (laminar) line.
- **Flow-control valve in series with the fill valve**: combined as
  ``C = (C_fc^-2 + C_fill^-2)^-1/2``, exact for two orifices with
  ``q ~ C sqrt(dp)`` in series, an approximation when choked.
- **Proportional valves**: opening follows the PWM duty (through the current
  driver) with a first-order lag; conductance is linear in the opening above
  an optional dead band.
- **Volumes**: isothermal (thin tubes exchange heat quickly), ``dp/dt = R T
  q_net / V``; the MPAM's own ~30 mm^3 (paper) is small beside its tubing,
  and its change with contraction is neglected.
- **Compressor**: on below a cut-in pressure and off above a cut-out
  pressure (hysteresis), delivery falling linearly to zero at its 1034 kPa
  maximum (paper: "operates the compressor when the value of pressure in
  reservoir falls below certain threshold").
- **Transducer and ADC**: ratiometric 0.5-4.5 V over 0-1034.2 kPa gauge,
  Gaussian noise, and the ATmega2560 transfer ``ADC = floor(V * 1024 / Vref)``
  (datasheet, section 26.7).

State is SI: gauge pressures in Pa (the rest of softcath speaks gauge), time
in s. Fault injection (:class:`PlantFaults`) models a stuck fill valve and a
broken transducer wire for the hardware-in-the-loop tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from ..errors import InputError

__all__ = [
    "PlantParams", "PlantFaults", "PlantState", "PneumaticPlant", "DEFAULT_PLANT",
    "orifice_mass_flow", "orifice_mass_flow_reference", "series_conductance",
    "transducer_voltage", "adc_code", "pressure_from_voltage", "RHO_ANR", "T_ANR",
]

#: Density of air at the ISO 8778 standard reference atmosphere (ANR: 20 degC,
#: 100 kPa, 65 % RH), kg/m^3; ISO 6358 conductances are defined with it.
RHO_ANR = 1.185
#: Temperature of the ANR reference atmosphere, K.
T_ANR = 293.15

#: 1 dm^3/(s bar) (the catalogue unit of sonic conductance) in m^3/(s Pa).
DM3_S_BAR = 1e-3 / 1e5


@dataclass(frozen=True)
class PlantParams:
    """Parameters of the pneumatic plant, SI. Each field says where its value comes from."""

    atmosphere: float = 101325.0
    """Ambient absolute pressure, Pa (ISO 2533 standard atmosphere)."""
    temperature: float = 293.15
    """Air temperature, K; isothermal model (assumed room temperature, 20 degC)."""
    gas_constant: float = 287.05
    """Specific gas constant of dry air, J/(kg K)."""

    reservoir_volume: float = 1e-3
    """Reservoir volume, m^3 (paper, section 2: "a 1 liter air reservoir")."""
    compressor_max: float = 1034e3
    """Compressor's maximum output, gauge Pa (paper, section 2: 1034 kPa / 150 psi)."""
    compressor_cut_in: float = 827e3
    """Regulating circuit switches the compressor on below this, gauge Pa (paper,
    section 2: "maintaining availability of 827 kPa (120 psi) at all times")."""
    compressor_cut_out: float = 965e3
    """...and off above this, gauge Pa (assumed: 140 psi, below the compressor's maximum)."""
    compressor_delivery: float = 20.0 / 60.0 * 1e-3 * RHO_ANR
    """Free-air delivery at zero back-pressure, kg/s (assumed: a small 20 L/min
    ANR diaphragm compressor); falls linearly to zero at ``compressor_max``."""
    reservoir_initial: float = 950e3
    """Reservoir pressure at t = 0, gauge Pa (assumed: just below cut-out, as the
    compressor leaves it after a cycle)."""

    flow_control_conductance: float = 0.01 * DM3_S_BAR
    """Sonic conductance of each flow-control (needle) valve, m^3/(s Pa) (assumed:
    0.01 dm^3/(s bar); the paper says only that it "limits the volume flow rate")."""
    fill_conductance: float = 0.05 * DM3_S_BAR
    """Sonic conductance of a fully open proportional fill valve, m^3/(s Pa)
    (assumed: 0.05 dm^3/(s bar), a miniature proportional valve of ~0.5 mm orifice)."""
    bleed_conductance: float = 0.05 * DM3_S_BAR
    """Sonic conductance of a fully open bleed valve, m^3/(s Pa) (same valve type)."""
    critical_ratio: float = 0.4
    """Critical pressure ratio b of the valves (assumed; small valves lie near 0.3-0.5)."""
    laminar_ratio: float = 0.995
    """Pressure ratio above which the ISO 6358 curve is replaced by a line (ISO 6358-1:2013)."""
    valve_time_constant: float = 0.004
    """Opening lag of a proportional valve behind its PWM duty, s (assumed: a few ms
    is typical of small proportional solenoid valves and their current drivers)."""
    valve_deadband: float = 0.0
    """Duty below which a valve stays shut (fraction; 0 = ideal current driver)."""

    muscle_volume: float = 30e-9
    """Air volume of one MPAM, m^3 (paper, section 2: "about 30 mm^3")."""
    tube_length: float = 1.0
    """Length of the tube from the valves to each MPAM, m (assumed)."""
    tube_inner_diameter: float = 1.0e-3
    """Inner diameter of that tube, m (assumed: 1 mm bore, to suit a 1.2 mm MPAM)."""
    dead_volume: float = 100e-9
    """Transducer port, fittings and valve cavities, m^3 (assumed)."""

    transducer_range: float = 1034.2e3
    """Full scale of the transducer, gauge Pa (paper: "range of 0 to 1034 kPa", 150 psi)."""
    transducer_zero: float = 0.5
    """Output at zero pressure, V (assumed: Honeywell's ratiometric 0.5-4.5 V output)."""
    transducer_span: float = 4.0
    """Output span over the full range, V (0.5-4.5 V)."""
    transducer_noise: float = 0.001
    """Output noise, V rms (assumed: 1 mV, about 0.26 kPa)."""
    adc_reference: float = 5.0
    """ADC reference (AVcc of the Arduino Mega), V."""
    adc_bits: int = 10
    """ATmega2560 ADC resolution (datasheet)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise InputError(f"plant parameter {f.name} must be a finite number, got {v!r}")
        positive = ("atmosphere", "temperature", "gas_constant", "reservoir_volume",
                    "compressor_max", "compressor_delivery", "flow_control_conductance",
                    "fill_conductance", "bleed_conductance", "valve_time_constant",
                    "muscle_volume", "tube_inner_diameter", "transducer_range",
                    "transducer_span", "adc_reference")
        for name in positive:
            if getattr(self, name) <= 0:
                raise InputError(f"plant parameter {name} = {getattr(self, name)} must be > 0")
        if not 0 < self.critical_ratio < self.laminar_ratio < 1:
            raise InputError("plant parameters need 0 < critical_ratio < laminar_ratio < 1, got "
                             f"{self.critical_ratio} and {self.laminar_ratio}")
        if not 0 <= self.valve_deadband < 1:
            raise InputError(f"valve_deadband = {self.valve_deadband} must be in [0, 1)")
        if not self.compressor_cut_in < self.compressor_cut_out <= self.compressor_max:
            raise InputError("plant parameters need compressor_cut_in < compressor_cut_out <= "
                             "compressor_max")
        if self.tube_length < 0 or self.dead_volume < 0 or self.transducer_noise < 0:
            raise InputError("tube_length, dead_volume and transducer_noise must be >= 0")

    @property
    def line_volume(self) -> float:
        """Air volume of one muscle's line: MPAM + tube + dead volume, m^3."""
        return (self.muscle_volume + self.dead_volume
                + math.pi / 4 * self.tube_inner_diameter**2 * self.tube_length)


DEFAULT_PLANT = PlantParams()


# --------------------------------------------------------------------------- flow

def orifice_mass_flow_reference(conductance: float, b: float, p1: float, p2: float,
                                temperature: float, laminar_ratio: float = 0.995) -> float:
    """ISO 6358 mass flow (kg/s) from absolute pressure p1 to p2, one scalar at a time.

    Positive from 1 to 2, negative when the flow reverses. The plain
    reference for :func:`orifice_mass_flow`.
    """
    sign = 1.0
    if p2 > p1:
        p1, p2, sign = p2, p1, -1.0
    if p1 <= 0 or conductance <= 0:
        return 0.0
    r = p2 / p1

    def phi(x: float) -> float:
        if x <= b:
            return 1.0
        return math.sqrt(max(0.0, 1.0 - ((x - b) / (1.0 - b)) ** 2))

    f = phi(r) if r <= laminar_ratio else phi(laminar_ratio) * (1 - r) / (1 - laminar_ratio)
    return sign * conductance * RHO_ANR * p1 * math.sqrt(T_ANR / temperature) * f


def _flow_kernel(c, p1, p2, b: float, laminar_ratio: float, k0: float) -> np.ndarray:
    """The ISO 6358 curve on float arrays of one shape, ufuncs only (no checks)."""
    up = np.maximum(p1, p2)
    down = np.minimum(p1, p2)
    # up == 0 means down == 0: r = 0 there, and the flow is 0 through `up`
    r = down / np.where(up > 0, up, 1.0)
    x = np.maximum((np.minimum(r, laminar_ratio) - b) / (1.0 - b), 0.0)
    # the laminar line near r = 1: phi(r_lam) (1 - r) / (1 - r_lam)
    phi = np.sqrt(1.0 - x * x) * np.minimum(1.0, (1.0 - r) / (1.0 - laminar_ratio))
    flow = c * k0 * up * phi
    return np.where(p2 > p1, -flow, flow)


def orifice_mass_flow(conductance, b: float, p1, p2, temperature: float,
                      laminar_ratio: float = 0.995) -> np.ndarray:
    """ISO 6358 mass flow (kg/s) from absolute p1 to p2, for arrays (broadcast) or scalars.

    Same curve as :func:`orifice_mass_flow_reference`; zero where both
    pressures are zero.
    """
    c, p1, p2 = np.broadcast_arrays(np.asarray(conductance, dtype=float),
                                    np.asarray(p1, dtype=float), np.asarray(p2, dtype=float))
    return _flow_kernel(c, p1, p2, b, laminar_ratio, RHO_ANR * math.sqrt(T_ANR / temperature))


def series_conductance(c1, c2) -> np.ndarray:
    """Two orifices in series, ``(c1^-2 + c2^-2)^-1/2``; zero if either is shut."""
    c1 = np.asarray(c1, dtype=float)
    c2 = np.asarray(c2, dtype=float)
    prod = c1 * c2
    den = np.sqrt(c1 * c1 + c2 * c2)
    return np.divide(prod, den, out=np.zeros(np.broadcast(prod, den).shape), where=prod > 0)


# --------------------------------------------------------------------------- sensor

def transducer_voltage(pressure_pa, params: PlantParams = DEFAULT_PLANT) -> np.ndarray:
    """Ideal transducer output (V) for gauge pressure (Pa), clipped to its supply."""
    v = params.transducer_zero + params.transducer_span * np.asarray(pressure_pa, float) \
        / params.transducer_range
    return np.clip(v, 0.0, params.adc_reference)


def pressure_from_voltage(volts, params: PlantParams = DEFAULT_PLANT) -> np.ndarray:
    """Inverse of :func:`transducer_voltage` (gauge Pa)."""
    return (np.asarray(volts, float) - params.transducer_zero) / params.transducer_span \
        * params.transducer_range


def adc_code(volts, params: PlantParams = DEFAULT_PLANT) -> np.ndarray:
    """ATmega2560 conversion, ``floor(V * 2^bits / Vref)`` clipped to the code range."""
    full = 1 << params.adc_bits
    codes = np.floor(np.asarray(volts, float) * full / params.adc_reference)
    return np.clip(codes, 0, full - 1).astype(np.int64)


# --------------------------------------------------------------------------- plant

@dataclass
class PlantFaults:
    """Injected hardware faults. NaN means "no fault"."""

    fill_stuck: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    """Opening (0-1) a fill valve is stuck at, whatever its duty."""
    bleed_limit: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    """Largest opening (0-1) a bleed valve reaches, e.g. a clogged silencer."""
    sensor_volts: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    """Voltage a broken transducer reads (0 V: unplugged, or an open wire with a pull-down)."""
    fill_route: np.ndarray = field(default_factory=lambda: np.arange(3))
    """Wiring of the fill valves: the output for muscle k drives the fill valve of
    line ``fill_route[k]`` (identity when wired right; [1, 0, 2] swaps R and G)."""
    bleed_route: np.ndarray = field(default_factory=lambda: np.arange(3))
    """The same for the bleed valves."""
    leak: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Sonic conductance of a leak from each line to the atmosphere, m^3/(s Pa)
    (a split MPAM, a loose fitting); in parallel with the bleed valve."""

    def clear(self) -> None:
        self.fill_stuck[:] = np.nan
        self.bleed_limit[:] = np.nan
        self.sensor_volts[:] = np.nan
        self.fill_route[:] = np.arange(3)
        self.bleed_route[:] = np.arange(3)
        self.leak[:] = 0.0

    def swap_fill(self, a: int, b: int) -> None:
        """Swap the fill-valve wires of muscles ``a`` and ``b``."""
        self.fill_route[[a, b]] = self.fill_route[[b, a]]

    def swap_bleed(self, a: int, b: int) -> None:
        """Swap the bleed-valve wires of muscles ``a`` and ``b``."""
        self.bleed_route[[a, b]] = self.bleed_route[[b, a]]


@dataclass(frozen=True)
class PlantState:
    """A snapshot of the plant (gauge pressures in Pa)."""

    time_s: float
    reservoir_pa: float
    muscle_pa: np.ndarray
    fill_open: np.ndarray
    bleed_open: np.ndarray
    compressor_on: bool


class PneumaticPlant:
    """Reservoir, compressor, three valve pairs and three muscle lines, stepped in time.

    ``step(fill, bleed, dt)`` holds the six duties (fractions) for ``dt``
    seconds and integrates with ``substeps_per_ms`` explicit midpoint steps
    per millisecond. The lines' fastest time constant is ~0.7 ms with the
    default valves; two steps per ms stay within 0.15 kPa of a 32-step
    solution over a full fill and vent (tests/test_hardware_plant.py).
    ``voltages()`` and ``adc_codes()`` give what the transducers and the ADC
    report now.
    """

    def __init__(self, params: PlantParams = DEFAULT_PLANT, *, seed: int | None = 0,
                 substeps_per_ms: int = 2) -> None:
        self.params = params
        self.faults = PlantFaults()
        self.rng = np.random.default_rng(seed)
        self.substeps_per_ms = int(substeps_per_ms)
        if self.substeps_per_ms < 1:
            raise InputError(f"substeps_per_ms = {substeps_per_ms} must be >= 1")
        p = params
        self._k_line = p.gas_constant * p.temperature / p.line_volume
        self._k_res = p.gas_constant * p.temperature / p.reservoir_volume
        self._k0 = RHO_ANR * math.sqrt(T_ANR / p.temperature)
        self.stick_volts = np.array([2.5, 2.5])
        self._up = np.empty(6)
        self._down = np.full(6, params.atmosphere)
        self._c = np.empty(6)  # the six conductances of a substep, fill then bleed
        self.reset()

    def reset(self, muscle_pa=0.0) -> None:
        p = self.params
        self.time_s = 0.0
        self._res = p.atmosphere + p.reservoir_initial
        self._line = np.full(3, p.atmosphere) + np.broadcast_to(np.asarray(muscle_pa, float), 3)
        self._fill = np.zeros(3)
        self._bleed = np.zeros(3)
        self.compressor_on = False

    # -- state
    @property
    def muscle_pa(self) -> np.ndarray:
        """Gauge pressure in each muscle line, Pa."""
        return self._line - self.params.atmosphere

    @property
    def reservoir_pa(self) -> float:
        return float(self._res - self.params.atmosphere)

    def state(self) -> PlantState:
        return PlantState(self.time_s, self.reservoir_pa, self.muscle_pa.copy(),
                          self._fill.copy(), self._bleed.copy(), self.compressor_on)

    # -- dynamics
    def _rates(self, res: float, line: np.ndarray, c: np.ndarray, comp: float):
        """d(reservoir)/dt and d(lines)/dt; ``c`` holds the 3 fill then the 3 bleed conductances."""
        p = self.params
        self._up[:3] = res
        self._up[3:] = line
        self._down[:3] = line
        q = _flow_kernel(c, self._up, self._down, p.critical_ratio, p.laminar_ratio, self._k0)
        return self._k_res * (comp - q[:3].sum()), self._k_line * (q[:3] - q[3:])

    def _compressor_flow(self, res: float) -> float:
        p = self.params
        gauge = res - p.atmosphere
        if self.compressor_on and gauge >= p.compressor_cut_out:
            self.compressor_on = False
        elif not self.compressor_on and gauge < p.compressor_cut_in:
            self.compressor_on = True
        if not self.compressor_on:
            return 0.0
        return p.compressor_delivery * max(0.0, 1.0 - gauge / p.compressor_max)

    def _opening_to_conductance(self, opening: np.ndarray, c_max: float) -> np.ndarray:
        db = self.params.valve_deadband
        return c_max * np.minimum(np.maximum((opening - db) / (1.0 - db), 0.0), 1.0)

    def step(self, fill_duty, bleed_duty, dt: float = 1e-3) -> None:
        """Advance ``dt`` seconds with the valve duties (fractions 0-1) held constant."""
        p = self.params
        fill = np.minimum(np.maximum(np.asarray(fill_duty, float), 0.0), 1.0) * np.ones(3)
        bleed = np.minimum(np.maximum(np.asarray(bleed_duty, float), 0.0), 1.0) * np.ones(3)
        if not (np.isfinite(fill).all() and np.isfinite(bleed).all()):
            raise InputError("valve duties must be finite fractions in [0, 1]")
        if not (math.isfinite(dt) and dt > 0):
            raise InputError(f"dt = {dt} s must be > 0")
        # wiring: what the output for muscle k commands reaches line route[k]
        routed = self.faults.fill_route, self.faults.bleed_route
        identity = np.arange(3)
        if not (np.array_equal(routed[0], identity) and np.array_equal(routed[1], identity)):
            f, b = np.empty(3), np.empty(3)
            f[routed[0]] = fill
            b[routed[1]] = bleed
            fill, bleed = f, b
        leak = self.faults.leak
        n = max(1, math.ceil(dt * 1e3 * self.substeps_per_ms - 1e-9))
        h = dt / n
        # valve openings: exact first-order response to a held duty
        a = math.exp(-dt / p.valve_time_constant)
        fill_end = fill + (self._fill - fill) * a
        bleed_end = bleed + (self._bleed - bleed) * a
        stuck = ~np.isnan(self.faults.fill_stuck)
        limited = ~np.isnan(self.faults.bleed_limit)
        any_stuck, any_limited = bool(stuck.any()), bool(limited.any())
        c = self._c
        res, line = self._res, self._line
        for k in range(n):
            w = math.exp(-(k + 0.5) * h / p.valve_time_constant)
            f_open = fill + (self._fill - fill) * w
            b_open = bleed + (self._bleed - bleed) * w
            if any_stuck:
                f_open = np.where(stuck, self.faults.fill_stuck, f_open)
            if any_limited:
                b_open = np.where(limited, np.minimum(b_open, self.faults.bleed_limit), b_open)
            c[:3] = series_conductance(p.flow_control_conductance,
                                       self._opening_to_conductance(f_open, p.fill_conductance))
            c[3:] = self._opening_to_conductance(b_open, p.bleed_conductance) + leak
            comp = self._compressor_flow(res)
            dr, dl = self._rates(res, line, c, comp)
            res_mid = res + 0.5 * h * dr
            line_mid = np.maximum(line + 0.5 * h * dl, 0.0)
            dr, dl = self._rates(res_mid, line_mid, c, comp)
            res = res + h * dr
            line = np.maximum(line + h * dl, 0.0)
        self._res, self._line = res, line
        self._fill = np.where(stuck, self.faults.fill_stuck, fill_end) if any_stuck else fill_end
        self._bleed = bleed_end
        self.time_s += dt

    # -- sensors
    def voltages(self) -> np.ndarray:
        """Transducer outputs R, G, B (V), with noise and injected faults."""
        p = self.params
        v = transducer_voltage(self.muscle_pa, p)
        if p.transducer_noise > 0:
            v = v + self.rng.normal(0.0, p.transducer_noise, 3)
        broken = ~np.isnan(self.faults.sensor_volts)
        v = np.where(broken, self.faults.sensor_volts, v)
        return np.clip(v, 0.0, p.adc_reference)

    def analog_inputs_mv(self) -> np.ndarray:
        """The five analog inputs the firmware samples (3 transducers, 2 stick axes), mV."""
        return np.concatenate([self.voltages(), self.stick_volts]) * 1e3

    def adc_codes(self) -> np.ndarray:
        """What the ATmega2560's ADC reads on its five channels now."""
        return adc_code(self.analog_inputs_mv() / 1e3, self.params)
