"""What the page and ``GET /api/state`` see: a loop step in the paper's units.

The control loop works in SI (``softcath.control.StepRecord``); this module is
the web edge where metres become millimetres and pascals kilopascals, and
every field says its unit in its name. The same function serves a live step
and a replayed one (:class:`softcath.store.StepFrame` has the same fields).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..control.stick import STICK_FULL_SCALE
from ..design import MUSCLE_NAMES, EndEffectorDesign
from ..units import KPA, MM

__all__ = ["state_dict", "empty_state", "design_summary", "workspace_dict"]


def _mm(v, nd: int = 3) -> list:
    # Micrometre resolution is far below what the model or the page can show and
    # keeps each WebSocket frame small.
    return np.round(np.asarray(v, dtype=float) / MM, nd).tolist()


def _kpa(v, nd: int = 2) -> list:
    return np.round(np.asarray(v, dtype=float) / KPA, nd).tolist()


def _clean(values: list) -> list:
    """NaN/inf (a lost link's measurement) to None: JSON has no NaN."""
    out = []
    for v in values:
        if isinstance(v, list):
            out.append(_clean(v))
        elif isinstance(v, float) and not math.isfinite(v):
            out.append(None)
        else:
            out.append(v)
    return out


def _flags(flags: Any) -> list[str]:
    if flags is None:
        return []
    words = flags.split(",") if isinstance(flags, str) else [str(f) for f in flags]
    # A back-end's own faults may repeat the loop's words (both say "estop"): once each.
    return [f for f in dict.fromkeys(words) if f]


def state_dict(rec: Any, *, step: int, backend: str, link_fresh: bool = True,
               age_s: float = 0.0) -> dict[str, Any]:
    """The JSON state of one loop step (fields of ``StepRecord``, SI) in mm and kPa.

    ``link_fresh`` is False when the loop has stopped producing steps; the
    page then shows the link as lost even if the last step said it was up.

    What the page shows is what the back-end reports, not what the host sent:
    ``pressures_kpa`` are the set-points the back-end (for a board or simavr,
    the firmware) says it holds, ``estop`` is its own E-stop state. The host's
    side is beside it: ``sent_kpa`` (what the loop last sent) and
    ``estop_pending`` (the host asserts an E-stop the back-end does not yet
    report). A record without the reported fields (an older recording) shows
    what was sent.
    """
    link_ok = bool(rec.link_ok) and link_fresh
    sector = getattr(rec, "sector", None)
    bb = getattr(rec, "backbone_m", None)
    pred = getattr(rec, "predicted_tip_m", None)
    measured = getattr(rec, "measured_tip_m", None)
    stick = rec.stick
    reported_sp = getattr(rec, "reported_setpoints_pa", None)
    reported_estop = getattr(rec, "reported_estop", None)
    estop = bool(rec.estop) if reported_estop is None else bool(reported_estop)
    return {
        "time_s": round(float(rec.time_s), 6),
        "step": int(step),
        # None while the loop is driven by a target rather than the stick.
        "stick": None if stick is None else [int(stick[0]), int(stick[1])],
        "target_mm": _clean(_mm(rec.target_m)),
        "reached_mm": _clean(_mm(rec.reached_m)),
        "pressures_kpa": _clean(_kpa(rec.setpoints_pa if reported_sp is None else reported_sp)),
        "sent_kpa": _clean(_kpa(rec.setpoints_pa)),
        "measured_kpa": _clean(_kpa(rec.measured_pa)),
        "tip_mm": _clean(_mm(rec.tip_m)),
        # the front-view tip the camera measured (closed loop); None: not measured
        "measured_tip_mm": [None, None] if measured is None else _clean(_mm(measured)),
        "predicted_tip_mm": [None, None, None] if pred is None else _clean(_mm(pred)),
        "backbone_mm": [] if bb is None else _clean(_mm(bb)),
        "clamped": bool(rec.clamped),
        "sector": None if sector is None else int(sector),
        "estop": estop,
        "estop_pending": bool(rec.estop) and not estop,
        "backend": backend,
        "link": "ok" if link_ok else "lost",
        "age_s": round(float(age_s), 3),
        "flags": _flags(getattr(rec, "flags", None)),
    }


def empty_state(backend: str) -> dict[str, Any]:
    """The state before the loop's first step: nothing known, link not yet up."""
    nan2, nan3 = [None, None], [None, None, None]
    return {"time_s": 0.0, "step": -1, "stick": None, "target_mm": nan2,
            "reached_mm": nan2, "pressures_kpa": nan3, "sent_kpa": nan3, "measured_kpa": nan3,
            "tip_mm": nan3, "measured_tip_mm": nan2, "predicted_tip_mm": nan3,
            "backbone_mm": [], "clamped": False,
            "sector": None, "estop": False, "estop_pending": False, "backend": backend,
            "link": "lost", "age_s": 0.0,
            "flags": ["no-step-yet"]}


def design_summary(design: EndEffectorDesign) -> dict[str, Any]:
    """The numbers the page needs to draw the device (mm, kPa, degrees)."""
    return {
        "muscles": list(MUSCLE_NAMES),
        "muscle_angles_deg": [round(math.degrees(a), 6) for a in design.muscle_angles],
        "muscle_offset_mm": design.muscle_offset / MM,
        "muscle_length_mm": design.muscle.length / MM,
        "backbone_length_mm": design.backbone_length / MM,
        "segments": design.segments,
        "max_pressure_kpa": design.max_pressure / KPA,
        "transducer_range_kpa": design.transducer_range / KPA,
    }


def clamp_outline_m(solver: Any, points: int = 24) -> np.ndarray:
    """The outline (n, 2) m the model-based IK clamps an outside target onto.

    A target beyond reach is moved along its ray until one muscle of its pair is
    at the maximum pressure (softcath.inverse.model): the region's edge is one
    muscle at the maximum and the other anywhere from off to the maximum. The
    A_i e_i hexagon (Fig. 21) joins its corners by straight lines, and the real
    edge bulges past it by up to a millimetre, so the page draws this one (on
    the solver's pair tables) and a clamped point lands on what is drawn.
    """
    from ..inverse.hexagon import SECTOR_PAIRS

    hi = float(solver.design.max_pressure)
    lows = [t.first_pressure_pa for t in solver.tables.tables]
    rows = []
    for i, j in SECTOR_PAIRS:
        for held, free in ((i, j), (j, i)):
            free_p = np.concatenate([[0.0], np.linspace(lows[free], hi, points)])
            p = np.zeros((free_p.size, 3))
            p[:, held] = hi
            p[:, free] = free_p
            rows.append(p)
    xy = solver.surface.tips(np.vstack(rows))[:, :2]
    # The region is star-shaped about the rest position: order the edge by angle, and
    # keep each corner (both muscles at the maximum, met from both sides) once.
    xy = xy[np.argsort(np.arctan2(xy[:, 1], xy[:, 0]))]
    keep = np.r_[True, np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-9]
    return xy[keep]


def workspace_dict(workspace: Any, solver: Any = None) -> dict[str, Any]:
    """The projected hexagon (``softcath.inverse.ProjectedWorkspace``) in mm (Fig. 21).

    ``stick_mm_per_unit`` is the paper's scale, max{A_i, ||A_i e_i + A_j e_j||} / 512
    (section 5.2): the page maps the on-screen stick with it. With the loop's
    ``solver``, ``outline_mm`` is the edge its model-based IK clamps onto
    (:func:`clamp_outline_m`).
    """
    extra = {} if solver is None else {"outline_mm": _mm(clamp_outline_m(solver))}
    return {**extra,
        "vertices_mm": _mm(workspace.vertices_m),
        "reach_mm": _mm(workspace.reach_m),
        "directions_deg": np.round(np.degrees(workspace.directions_rad), 6).tolist(),
        "radius_mm": round(workspace.radius_m / MM, 6),
        "inradius_mm": round(workspace.inradius_m / MM, 6),
        "stick_mm_per_unit": workspace.stick_scale_m(STICK_FULL_SCALE) / MM,
        "stick_full_scale": STICK_FULL_SCALE,
    }
