"""Measurements a calibration fits: MPAM pressure-contraction tables and measured tips.

Two kinds of data, each a dataclass in SI:

* :class:`MuscleTable` — one MPAM on the bench (paper, section 3.2, Fig. 6-8):
  pressure, axial load and the contraction it gave, optionally the muscle's
  length when several lengths are measured (Fig. 6: 40 mm, Fig. 7: 60 mm).
* :class:`TipTable` — the end-effector (section 4.1, Fig. 15-18): the three
  pressures and the measured tip position in the base frame.

They come from files (:func:`load_data`), which speak mm, kPa and N and name
the unit in every column:

=============  ===================================================================
CSV, muscle    ``pressure_kpa,contraction_mm`` and optionally ``force_n``,
               ``length_mm`` (the muscle's rest length)
CSV, tips      ``pressure_r_kpa,pressure_g_kpa,pressure_b_kpa,tip_x_mm,tip_y_mm``
               and optionally ``tip_z_mm``
JSON           measured tips, one object or a list: ``{"tip_mm": [x, y, z],
               "pressures_kpa": {"R": .., "G": .., "B": ..}}``; or ``time_s``
               instead of the pressures, joined with a recording
SQLite         a ``softcath teleop`` recording (:mod:`softcath.store`): its
               *measured* pressures, joined by time with measured tips given
               separately (the recording's own tip columns are the model's
               forward kinematics, so fitting them would fit the model to itself);
               or, without separate tips, a closed-loop session's own measured
               tips (:func:`load_session`)
=============  ===================================================================

Every file is checked before any fit: missing or misnamed columns, a column
in another unit (``pressure_psi``, ``contraction_m``), NaN or empty cells,
negative pressures and loads, and values that only make sense in another unit
(pressures in Pa, tips in metres) are refused with the row and column named.
"""

from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..design import MUSCLE_NAMES, EndEffectorDesign
from ..errors import InputError
from ..fileio import read_text
from ..units import KPA, MM

__all__ = [
    "MuscleTable",
    "TipTable",
    "Dataset",
    "MUSCLE_COLUMNS",
    "TIP_COLUMNS",
    "load_data",
    "load_csv",
    "load_tips_json",
    "load_recording",
    "load_session",
    "SessionTable",
    "MIN_SESSION_DWELLS",
    "check_against_design",
    "EXAMPLES",
    "example_path",
]

#: Muscle table columns: name -> (required, SI factor, what).
MUSCLE_COLUMNS: dict[str, tuple[bool, float, str]] = {
    "pressure_kpa": (True, KPA, "gauge pressure in the muscle"),
    "contraction_mm": (True, MM, "measured contraction l_0 - l, positive = shorter"),
    "force_n": (False, 1.0, "axial load on the muscle (default 0: free contraction)"),
    "length_mm": (False, MM, "rest length l_0 of the measured muscle (default: the "
                               "design's)"),
}

#: Tip table columns: name -> (required, SI factor, what).
TIP_COLUMNS: dict[str, tuple[bool, float, str]] = {
    "pressure_r_kpa": (True, KPA, "pressure in muscle R"),
    "pressure_g_kpa": (True, KPA, "pressure in muscle G"),
    "pressure_b_kpa": (True, KPA, "pressure in muscle B"),
    "tip_x_mm": (True, MM, "measured tip, x (base frame)"),
    "tip_y_mm": (True, MM, "measured tip, y"),
    "tip_z_mm": (False, MM, "measured tip, z (along the un-actuated axis); "
                              "leave it out for front-view data"),
}

# What each quantity's unit must be, to recognise a column in another unit.
_QUANTITY_UNITS = {
    "pressure": "kpa", "pressure_r": "kpa", "pressure_g": "kpa", "pressure_b": "kpa",
    "contraction": "mm", "force": "n", "length": "mm",
    "tip_x": "mm", "tip_y": "mm", "tip_z": "mm",
}
_OTHER_UNITS = ("pa", "kpa", "mpa", "psi", "bar", "mbar", "atm", "m", "cm", "mm", "um",
                "in", "inch", "n", "mn", "kn", "kgf", "gf", "lbf", "g", "kg")
_CSV_LAYOUTS = ("muscle: pressure_kpa,contraction_mm[,force_n][,length_mm]; "
                "tips: pressure_r_kpa,pressure_g_kpa,pressure_b_kpa,tip_x_mm,tip_y_mm"
                "[,tip_z_mm]")


@dataclass(frozen=True)
class MuscleTable:
    """Bench measurements of one kind of MPAM (SI, shape (N,) each).

    ``length`` holds each row's muscle rest length, NaN where the design's is meant.
    """

    source: str
    pressure: np.ndarray
    force: np.ndarray
    contraction: np.ndarray
    length: np.ndarray

    def __len__(self) -> int:
        return int(self.pressure.shape[0])

    kind = "muscle"


@dataclass(frozen=True)
class TipTable:
    """Measured tip positions and the pressures that gave them (SI).

    ``pressures`` is (N, 3) in order R, G, B; ``tip`` (N, 3) in the base frame,
    with NaN in z where only the front view (x, y) was measured.
    """

    source: str
    pressures: np.ndarray
    tip: np.ndarray

    def __len__(self) -> int:
        return int(self.pressures.shape[0])

    @property
    def has_z(self) -> bool:
        return bool(np.all(np.isfinite(self.tip[:, 2])))

    kind = "tips"


Dataset = MuscleTable | TipTable


# --------------------------------------------------------------------------- CSV

def _column_unit_error(name: str) -> str | None:
    """A message if ``name`` is a known quantity in a unit softcath's files do not use."""
    for quantity, unit in _QUANTITY_UNITS.items():
        if name == quantity:
            return (f"column {name!r} does not say its unit; name it "
                    f"'{quantity}_{unit}' and give the values in {_unit_label(unit)}")
        m = re.fullmatch(re.escape(quantity) + r"_([a-z]+)", name)
        if m and m.group(1) != unit and m.group(1) in _OTHER_UNITS:
            return (f"column {name!r} is in {m.group(1)}; softcath's data files use "
                    f"{_unit_label(unit)}: convert the values and name the column "
                    f"'{quantity}_{unit}'")
    return None


def _unit_label(unit: str) -> str:
    return {"kpa": "kPa", "mm": "mm", "n": "N"}[unit]


def _parse_number(text: str, row: int, column: str, where: str) -> float:
    t = text.strip()
    if t == "":
        raise InputError(f"{where}: row {row}, column {column!r} is empty")
    try:
        v = float(t)
    except ValueError:
        raise InputError(f"{where}: row {row}, column {column!r}: {t!r} is not a number")\
            from None
    if math.isnan(v):
        raise InputError(f"{where}: row {row}, column {column!r} is NaN; remove the row or "
                         "give the measured value")
    if math.isinf(v):
        raise InputError(f"{where}: row {row}, column {column!r} is infinite ({t})")
    return v


def load_csv(path: str | Path) -> Dataset:
    """A muscle or tip table from a CSV file (layout from the header; module docstring).

    Lines starting with ``#`` are comments. Column names are case-insensitive.
    Columns that are not part of the layout (``trial``, ``time_s``) are kept out
    of the fit; a known quantity in another unit is refused.
    """
    p = Path(path)
    where = str(p)
    text = read_text(p, "data file", encoding="utf-8-sig")
    lines = [(n, line) for n, line in enumerate(text.splitlines(), start=1)
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise InputError(f"data file {where!r} is empty; expected a header line ({_CSV_LAYOUTS})")
    reader = csv.reader([line for _, line in lines])
    rows = list(reader)
    header = [h.strip().lower() for h in rows[0]]
    for h in header:
        msg = _column_unit_error(h)
        if msg:
            raise InputError(f"{where}: {msg}")
    dup = {h for h in header if header.count(h) > 1}
    if dup:
        raise InputError(f"{where}: column {sorted(dup)[0]!r} appears twice")
    is_muscle = "contraction_mm" in header
    is_tip = any(h.startswith("tip_") for h in header)
    if is_muscle and is_tip:
        raise InputError(f"{where}: the file mixes muscle columns (contraction_mm) and tip "
                         "columns (tip_*_mm); put each kind of measurement in its own file")
    if not (is_muscle or is_tip):
        raise InputError(f"{where}: cannot tell the layout from the columns "
                         f"{', '.join(header)}; expected {_CSV_LAYOUTS}")
    layout = MUSCLE_COLUMNS if is_muscle else TIP_COLUMNS
    missing = [c for c, (req, _, _) in layout.items() if req and c not in header]
    if missing:
        raise InputError(f"{where}: missing column(s) {', '.join(missing)}; a "
                         f"{'muscle' if is_muscle else 'tip'} table has "
                         f"{', '.join(c for c in layout)} (optional: "
                         f"{', '.join(c for c, v in layout.items() if not v[0])})")
    idx = {c: header.index(c) for c in layout if c in header}
    values: dict[str, list[float]] = {c: [] for c in idx}
    for k, row in enumerate(rows[1:], start=1):
        line_no = lines[k][0]
        if len(row) != len(header):
            raise InputError(f"{where}: line {line_no} has {len(row)} fields, the header "
                             f"has {len(header)}")
        for c, i in idx.items():
            values[c].append(_parse_number(row[i], line_no, c, where))
    n = len(rows) - 1
    if n == 0:
        raise InputError(f"{where}: the file has a header but no data rows")
    arr = {c: np.asarray(v, dtype=float) * layout[c][1] for c, v in values.items()}
    if is_muscle:
        table = MuscleTable(where, arr["pressure_kpa"],
                            arr.get("force_n", np.zeros(n)), arr["contraction_mm"],
                            arr.get("length_mm", np.full(n, np.nan)))
    else:
        pressures = np.stack([arr[f"pressure_{m.lower()}_kpa"] for m in MUSCLE_NAMES], axis=1)
        tip = np.stack([arr["tip_x_mm"], arr["tip_y_mm"],
                        arr.get("tip_z_mm", np.full(n, np.nan))], axis=1)
        table = TipTable(where, pressures, tip)
    _check_signs(table)
    return table


def _check_signs(table: Dataset) -> None:
    where = table.source
    if isinstance(table, MuscleTable):
        checks = (("pressure_kpa", table.pressure / KPA, "a gauge pressure cannot be negative"),
                  ("force_n", table.force, "a muscle only takes tension (force >= 0 N)"))
        for name, v, why in checks:
            bad = np.flatnonzero(v < 0)
            if bad.size:
                raise InputError(f"{where}: data row {bad[0] + 1}, {name} = {v[bad[0]]:.6g}: "
                                 f"{why}")
        bad = np.flatnonzero(~(np.isnan(table.length) | (table.length > 0)))
        if bad.size:
            raise InputError(f"{where}: data row {bad[0] + 1}, length_mm = "
                             f"{table.length[bad[0]] / MM:.6g} must be > 0 mm")
    else:
        bad = np.argwhere(table.pressures < 0)
        if bad.size:
            r, c = bad[0]
            raise InputError(f"{where}: data row {r + 1}, pressure_{'rgb'[c]}_kpa = "
                             f"{table.pressures[r, c] / KPA:.6g}: a gauge pressure cannot "
                             "be negative")


# --------------------------------------------------------------------------- JSON

def _json_entries(data) -> list:
    if isinstance(data, list):
        return data
    if isinstance(data, dict):
        for key in ("measurements", "reconstructions", "frames"):
            if isinstance(data.get(key), list):
                return data[key]
        return [data]
    return []


def _triple(value, what: str, where: str, k: int) -> list[float]:
    if isinstance(value, dict):
        try:
            value = [value.get(m, value.get(m.lower(), 0.0)) for m in MUSCLE_NAMES]
        except AttributeError:
            value = None
    if not isinstance(value, (list, tuple)):
        raise InputError(f"{where}: entry {k}: {what} must be a list or an R/G/B object")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"{where}: entry {k}: {what} has a value {v!r} that is not a "
                             "finite number")
        out.append(float(v))
    return out


def load_tips_json(path: str | Path) -> tuple[TipTable | None, np.ndarray, np.ndarray]:
    """Measured tips from JSON (softcath vision output; module docstring).

    Returns ``(table, times_s, tips_m)``: ``table`` when every entry carries its
    pressures (else None), and the entries' ``time_s`` (NaN where absent) and
    tips for joining with a recording.
    """
    p = Path(path)
    where = str(p)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read tips file {where!r}: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"tips file {where!r} is not valid JSON: {exc}") from None
    entries = _json_entries(data)
    if not entries or not all(isinstance(e, dict) for e in entries):
        raise InputError(f"{where}: expected an object with 'tip_mm' (and 'pressures_kpa' "
                         "or 'time_s'), or a list of them")
    tips, times, pressures = [], [], []
    for k, e in enumerate(entries):
        for bad_key in ("tip_m", "tip", "tip_um"):
            if bad_key in e and "tip_mm" not in e:
                raise InputError(f"{where}: entry {k} has {bad_key!r}; softcath's files give "
                                 "the tip as 'tip_mm' in millimetres")
        if "tip_mm" not in e:
            raise InputError(f"{where}: entry {k} has no 'tip_mm'")
        tip = _triple(e["tip_mm"], "tip_mm", where, k)
        if len(tip) not in (2, 3):
            raise InputError(f"{where}: entry {k}: tip_mm needs 2 (x, y) or 3 values, got "
                             f"{len(tip)}")
        tips.append((tip + [math.nan])[:3])
        t = e.get("time_s")
        if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float))
                              or not math.isfinite(t)):
            raise InputError(f"{where}: entry {k}: time_s = {t!r} is not a finite number")
        times.append(math.nan if t is None else float(t))
        pk = e.get("pressures_kpa", e.get("pressure_kpa"))
        if pk is None and any(k_.startswith("pressure") for k_ in e):
            other = next(k_ for k_ in e if k_.startswith("pressure"))
            raise InputError(f"{where}: entry {k} has {other!r}; give the pressures as "
                             "'pressures_kpa' in kPa")
        pressures.append(None if pk is None else _triple(pk, "pressures_kpa", where, k))
    tip_m = np.asarray(tips, dtype=float) * MM
    times_s = np.asarray(times, dtype=float)
    table = None
    if all(pv is not None for pv in pressures):
        if any(len(pv) != 3 for pv in pressures):
            raise InputError(f"{where}: pressures_kpa needs the three pressures R, G, B")
        table = TipTable(where, np.asarray(pressures, dtype=float) * KPA, tip_m)
        _check_signs(table)
    return table, times_s, tip_m


def _load_tip_times(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Times (s) and tips (m) from a JSON file or a CSV ``time_s,tip_x_mm,tip_y_mm[,tip_z_mm]``."""
    p = Path(path)
    if p.suffix.lower() == ".json":
        _, times, tips = load_tips_json(p)
    else:
        try:
            text = p.read_text(encoding="utf-8-sig")
        except OSError as exc:
            raise InputError(f"cannot read tips file {str(p)!r}: {exc.strerror}") from None
        rows = [r for r in csv.reader(line for line in text.splitlines()
                                      if line.strip() and not line.lstrip().startswith("#"))]
        if not rows:
            raise InputError(f"tips file {str(p)!r} is empty")
        header = [h.strip().lower() for h in rows[0]]
        for h in header:
            msg = _column_unit_error(h)
            if msg:
                raise InputError(f"{p}: {msg}")
        need = ["time_s", "tip_x_mm", "tip_y_mm"]
        missing = [c for c in need if c not in header]
        if missing:
            raise InputError(f"{p}: missing column(s) {', '.join(missing)}; tips to join with "
                             "a recording need time_s,tip_x_mm,tip_y_mm[,tip_z_mm]")
        cols = need + (["tip_z_mm"] if "tip_z_mm" in header else [])
        vals = [[_parse_number(r[header.index(c)], k, c, str(p)) for c in cols]
                for k, r in enumerate(rows[1:], start=2)]
        if not vals:
            raise InputError(f"{p}: the file has a header but no data rows")
        a = np.asarray(vals, dtype=float)
        times = a[:, 0]
        tips = np.full((len(a), 3), np.nan)
        tips[:, :a.shape[1] - 1] = a[:, 1:] * MM
    if np.any(np.isnan(times)):
        raise InputError(f"{p}: every measured tip needs a time_s to be joined with the "
                         "recording")
    return times, tips


#: Fewest places a session must hold the tip still at (dwells) before it is fitted.
MIN_SESSION_DWELLS = 5


@dataclass(frozen=True)
class SessionTable(TipTable):
    """The measured tips of a closed-loop session and the pressures at them (SI).

    One row per *dwell*: a run of usable steps at the same pressures, averaged
    (:func:`load_session`); ``dwell_steps`` says how many steps each row holds,
    and the counts what happened to the other steps. ``tip`` holds the front
    view only (z NaN).
    """

    session_id: int = 0
    steps: int = 0             #: steps in the session
    measured: int = 0          #: steps with a measured tip
    tracking_lost: int = 0     #: steps the closed loop had lost the tip mark
    open_loop: int = 0         #: steps no camera measured (open loop, or older files)
    repeated: int = 0          #: measured steps repeating the step before (one camera frame)
    moving: int = 0            #: measured steps skipped: the pressures moved in the window
    link_down: int = 0         #: measured steps skipped: the back-end's link was down
    from_setpoints: int = 0    #: used steps without transducer readings (set-points used)
    dwell_steps: np.ndarray = None  #: (rows,) steps averaged into each row

    def counts(self) -> dict[str, int]:
        """What happened to the session's steps, by name (for reports)."""
        return {"session": self.session_id, "steps": self.steps, "measured": self.measured,
                "used": self.used, "dwells": len(self), "tracking_lost": self.tracking_lost,
                "open_loop": self.open_loop, "repeated": self.repeated,
                "moving": self.moving, "link_down": self.link_down,
                "from_setpoints": self.from_setpoints}

    @property
    def used(self) -> int:
        """Steps averaged into the rows."""
        return int(np.sum(self.dwell_steps)) if self.dwell_steps is not None else len(self)

    def describe(self) -> str:
        """The counts in words."""
        return (f"{self.used} of {self.steps} steps used, in {len(self)} dwell(s): "
                + self._skips())

    def _skips(self) -> str:
        return (f"{self.measured} measured, {self.tracking_lost} with tracking lost, "
                f"{self.open_loop} open loop; skipped of the measured: {self.repeated} "
                f"repeating a frame, {self.moving} while the pressures moved, "
                f"{self.link_down} with the link down")


def _steady(time_s: np.ndarray, pressures: np.ndarray, candidates: np.ndarray,
            window_s: float, tolerance_pa: float) -> np.ndarray:
    """Which candidate steps saw no pressure move more than ``tolerance_pa`` in the
    ``window_s`` before them (the camera's frame is older than the step it is recorded in)."""
    start = np.searchsorted(time_s, time_s - window_s, side="left")
    ok = np.zeros(len(time_s), dtype=bool)
    for k in np.flatnonzero(candidates):
        window = pressures[start[k]:k + 1]
        ok[k] = bool(np.all(np.abs(window - pressures[k]) <= tolerance_pa))
    return ok


def _dwells(time_s: np.ndarray, pressures: np.ndarray, use: np.ndarray, gap_s: float,
            tolerance_pa: float) -> list[np.ndarray]:
    """Indices of the used steps, grouped into runs at one pressure (:func:`load_session`)."""
    groups: list[list[int]] = []
    for k in np.flatnonzero(use):
        if groups:
            first, last = groups[-1][0], groups[-1][-1]
            if (time_s[k] - time_s[last] <= gap_s + 1e-9
                    and np.all(np.abs(pressures[k] - pressures[first]) <= tolerance_pa)):
                groups[-1].append(int(k))
                continue
        groups.append([int(k)])
    return [np.array(g) for g in groups]


def load_session(path: str | Path, session: int | None = None, *,
                 steady_kpa: float = 5.0, steady_s: float = 0.1) -> SessionTable:
    """The measured tips of a closed-loop session at its dwells, to fit the design to.

    A step is used when the camera measured its tip (schema version 2,
    :mod:`softcath.store.schema`) and is skipped, counted, otherwise: tracking
    lost, open loop (no measurement), a measurement repeating the step before
    (the loop runs faster than the camera: one frame is counted once), the
    back-end's link down, or pressures that moved more than ``steady_kpa`` in
    the ``steady_s`` before the step (the frame was exposed up to a frame or two
    before the step, so a tip on the move does not belong to the step's
    pressures). The pressures are the transducers' readings where recorded,
    else the set-points; readings a fraction of a kPa above the session design's
    maximum (the pressure controller's overshoot) are taken at the maximum.

    The used steps are grouped into *dwells*: runs of steps no more than
    ``steady_s`` apart whose pressures stay within ``steady_kpa`` of the run's
    first; each dwell gives one row, its steps' mean pressures and mean tip.
    The frames of one held pose are not independent measurements (the
    tracker's error at a pose repeats from frame to frame), so the fit's
    noise estimate and intervals come from the scatter between dwells.

    Raises InputError for an older recording without measured tips, or a session
    with fewer than :data:`MIN_SESSION_DWELLS` dwells (naming the counts).
    """
    from ..store.reader import Recording
    from ..store.schema import columns_of

    where = str(path)
    if not (math.isfinite(steady_kpa) and steady_kpa > 0):
        raise InputError(f"steady_kpa = {steady_kpa} kPa must be a positive number")
    if not (math.isfinite(steady_s) and 0 <= steady_s <= 10):
        raise InputError(f"steady_s = {steady_s} s is out of range; allowed [0, 10] s")
    with Recording(path) as rec:
        if "camera_tracking" not in columns_of(rec.version):
            raise InputError(
                f"{where}: a recording of schema version {rec.version} holds no measured "
                "tips (its tip_*_mm columns are the model's own forward kinematics, not "
                "measurements); give the measured tips with --tips FILE, or record a "
                "closed-loop session (teleop --closed-loop --record)")
        info = rec.session(session)
        steps = rec.steps(info.id, backbone=False)
    n = len(steps)
    seen = steps.camera_tracking == 1
    seen &= np.all(np.isfinite(steps.measured_tip_m), axis=1)
    if not seen.any():
        raise InputError(
            f"{where}, session {info.id}: none of its {n} steps holds a measured tip (open "
            "loop, or tracking lost); its tip_*_mm columns are the model's own forward "
            "kinematics, not measurements: give the measured tips with --tips FILE, or "
            "record a closed-loop session (teleop --closed-loop --record)")
    lost = int(np.sum(steps.camera_tracking == 0))
    xy = steps.measured_tip_m
    repeat = np.zeros(n, dtype=bool)
    if n > 1:
        repeat[1:] = seen[1:] & seen[:-1] & np.all(xy[1:] == xy[:-1], axis=1)
    readings = np.all(np.isfinite(steps.measured_pa), axis=1)
    pressures = np.where(readings[:, None], steps.measured_pa, steps.setpoints_pa)
    pressures = np.clip(np.nan_to_num(pressures, nan=0.0), 0.0, None)
    if info.design is not None:
        top = info.design.max_pressure
        over = (pressures > top) & (pressures <= top + KPA)
        pressures = np.where(over, top, pressures)
    link = steps.link_ok
    candidates = seen & ~repeat & link
    steady = _steady(steps.time_s, pressures, candidates, steady_s, steady_kpa * KPA)
    use = candidates & steady
    groups = _dwells(steps.time_s, pressures, use, steady_s, steady_kpa * KPA)
    mean_p = np.array([pressures[g].mean(axis=0) for g in groups]).reshape(-1, 3)
    tip = np.full((len(groups), 3), np.nan)
    if groups:
        tip[:, :2] = [xy[g].mean(axis=0) for g in groups]
    table = SessionTable(
        f"{where} (session {info.id})", mean_p, tip, session_id=info.id, steps=n,
        measured=int(seen.sum()), tracking_lost=lost,
        open_loop=int(np.sum(steps.camera_tracking < 0)), repeated=int(repeat.sum()),
        moving=int(np.sum(candidates & ~steady)), link_down=int(np.sum(seen & ~repeat & ~link)),
        from_setpoints=int(np.sum(use & ~readings)),
        dwell_steps=np.array([len(g) for g in groups], dtype=int))
    if len(table) < MIN_SESSION_DWELLS:
        raise InputError(
            f"{where}, session {info.id}: {table.used} usable measured step(s) in "
            f"{len(table)} dwell(s) (of {n} steps: {table._skips()}); calibrating on a "
            f"session needs the tip held still at {MIN_SESSION_DWELLS} places at least: "
            "record a closed-loop session that holds the tip at several places (teleop "
            "--closed-loop --record, servo --tour N --record), or loosen --steady-kpa")
    return table


def load_recording(path: str | Path, tips: str | Path | None, *,
                   session: int | None = None, max_gap_s: float = 0.05) -> TipTable:
    """Measured pressures from a recording, joined by time with measured tips.

    Each tip at time ``t`` takes the measured pressures of the recorded step
    nearest to ``t``; a tip farther than ``max_gap_s`` from every step is
    refused (the pressures at that moment are unknown).
    """
    from ..store.reader import Recording

    where = str(path)
    if tips is None:
        raise InputError(
            f"{where}: a recording's tip_x_mm/tip_y_mm/tip_z_mm columns are the model's own "
            "forward kinematics at the measured pressures, not measurements; give the "
            "measured tips with --tips FILE (JSON with time_s and tip_mm, or CSV "
            "time_s,tip_x_mm,tip_y_mm[,tip_z_mm]), or fit a closed-loop session's own "
            "measured tips (load_session)")
    times, tip_m = _load_tip_times(tips)
    try:
        with Recording(path) as rec:
            steps = rec.steps(session)
    except InputError:
        raise
    except Exception as exc:  # sqlite3 errors: not a softcath recording
        raise InputError(f"{where} is not a readable softcath recording: {exc}") from None
    if len(steps) == 0:
        raise InputError(f"{where}: the session has no recorded steps")
    t = steps.time_s
    k = np.clip(np.searchsorted(t, times), 1, len(t) - 1) if len(t) > 1 else \
        np.zeros(len(times), dtype=int)
    if len(t) > 1:
        k = np.where(np.abs(t[k - 1] - times) <= np.abs(t[k] - times), k - 1, k)
    gap = np.abs(t[k] - times)
    far = np.flatnonzero(gap > max_gap_s)
    if far.size:
        j = far[0]
        raise InputError(f"{tips}: tip at time_s = {times[j]:.6g} is {gap[j]:.3g} s from the "
                         f"nearest recorded step (allowed {max_gap_s:g} s); the pressures at "
                         "that moment are unknown")
    pressures = steps.measured_pa[k]
    if not np.all(np.isfinite(pressures)):
        raise InputError(f"{where}: the recording has no measured pressures at some of the "
                         "tips' times")
    table = TipTable(f"{where} + {tips}", np.clip(pressures, 0.0, None), tip_m)
    return table


# --------------------------------------------------------------------------- dispatch

#: Example data shipped with softcath, by the name ``--data`` also accepts:
#: the paper's stated (measured) figures, and synthetic bench data with known truth.
EXAMPLES: dict[str, str] = {
    "paper-figures": "paper_figures.toml",
    "bench-synthetic": "bench_synthetic.csv",
}


def example_path(name: str) -> Path:
    """The file of the shipped example ``name`` (one of :data:`EXAMPLES`)."""
    from importlib import resources

    if name not in EXAMPLES:
        raise InputError(f"unknown example data {name!r}; choose one of {', '.join(EXAMPLES)}")
    return Path(str(resources.files("softcath").joinpath("data", "calibration",
                                                           EXAMPLES[name])))


def load_data(path: str | Path, *, tips: str | Path | None = None,
              session: int | None = None, steady_kpa: float = 5.0,
              steady_s: float = 0.1) -> Dataset:
    """Read a data file by its extension: ``.csv``, ``.json``, a recording (``.sqlite``).

    A recording with ``tips`` takes its measured pressures at the tips' times
    (:func:`load_recording`); without, its session's own measured tips
    (:func:`load_session`, with ``steady_kpa`` and ``steady_s``).

    ``.toml`` files are stated figures (:mod:`.figures`). A name of
    :data:`EXAMPLES` (``paper-figures``, ``bench-synthetic``) that is not a file
    here reads the example shipped with softcath.
    """
    if isinstance(path, str) and path in EXAMPLES and not Path(path).exists():
        path = example_path(path)
    p = Path(path)
    suffix = p.suffix.lower()
    if not p.exists():
        raise InputError(f"data file {str(p)!r} does not exist")
    if suffix in (".sqlite", ".sqlite3", ".db"):
        if tips is None:
            return load_session(p, session, steady_kpa=steady_kpa, steady_s=steady_s)
        return load_recording(p, tips, session=session)
    if tips is not None:
        raise InputError("--tips joins measured tips with a recording (.sqlite/.db); "
                         f"{str(p)!r} is not one")
    if suffix == ".json":
        table, _, _ = load_tips_json(p)
        if table is None:
            raise InputError(f"{p}: entries without 'pressures_kpa' need a recording to "
                             "take the pressures from: --data RECORDING.sqlite --tips "
                             f"{p.name}")
        return table
    if suffix in (".csv", ".txt", ""):
        return load_csv(p)
    if suffix == ".toml":
        from .figures import load_figures

        return load_figures(p)
    raise InputError(f"data file {str(p)!r}: unknown kind {suffix!r}; give a .csv, .json or "
                     "a recording (.sqlite), or stated figures (.toml)")


def check_against_design(table: Dataset, design: EndEffectorDesign) -> None:
    """Refuse values the design cannot have produced, naming the likely unit mix-up."""
    where = table.source
    if isinstance(table, MuscleTable):
        hi = design.transducer_range
        bad = np.flatnonzero(table.pressure > hi)
        if bad.size:
            v = table.pressure[bad[0]] / KPA
            raise InputError(f"{where}: data row {bad[0] + 1}, pressure_kpa = {v:.6g} is above "
                             f"the transducer range {hi / KPA:.6g} kPa; were the pressures "
                             "given in Pa or psi?")
        length = np.where(np.isnan(table.length), design.muscle.length, table.length)
        bad = np.flatnonzero(np.abs(table.contraction) >= length)
        if bad.size:
            j = bad[0]
            raise InputError(f"{where}: data row {j + 1}, contraction_mm = "
                             f"{table.contraction[j] / MM:.6g} is not smaller than the "
                             f"muscle's length {length[j] / MM:.6g} mm; were the values in "
                             "another unit?")
        if np.max(table.pressure) > 200 * KPA and np.max(np.abs(table.contraction)) < 0.05 * MM:
            raise InputError(f"{where}: every contraction is below 0.05 mm although the "
                             f"pressure reaches {np.max(table.pressure) / KPA:.6g} kPa; were "
                             "the contractions given in metres?")
        bad = np.flatnonzero(length <= 2 * design.muscle.frustum_length)
        if bad.size:
            raise InputError(f"{where}: data row {bad[0] + 1}, length_mm = "
                             f"{length[bad[0]] / MM:.6g} must exceed twice the frustum length "
                             f"({2 * design.muscle.frustum_length / MM:.6g} mm)")
    else:
        hi = design.max_pressure
        bad = np.argwhere(table.pressures > hi)
        if bad.size:
            r, c = bad[0]
            v = table.pressures[r, c] / KPA
            hint = "; were the pressures given in Pa or psi?" if v > design.transducer_range \
                / KPA else ""
            raise InputError(f"{where}: data row {r + 1}, pressure_{'rgb'[c]}_kpa = {v:.6g} is "
                             f"above the design's max_pressure {hi / KPA:.6g} kPa{hint}")
        base_to_tip = np.linalg.norm(np.nan_to_num(table.tip), axis=1)
        reach = design.beam_length + design.backbone_length
        bad = np.flatnonzero(base_to_tip > reach)
        if bad.size:
            j = bad[0]
            raise InputError(f"{where}: data row {j + 1}: the tip is {base_to_tip[j] / MM:.6g} "
                             f"mm from the base, farther than the end-effector can reach "
                             f"({reach / MM:.6g} mm); were the tips in another unit?")
        if table.has_z and np.max(base_to_tip) < 0.1 * design.backbone_length:
            raise InputError(f"{where}: every tip lies within "
                             f"{0.1 * design.backbone_length / MM:.3g} mm of the base, which "
                             f"a {design.backbone_length / MM:.3g} mm backbone cannot do; "
                             "were the tips given in metres?")
