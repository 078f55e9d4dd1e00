"""The paper's stated numbers, each with the place it is stated: the one copy softcath uses.

Ashwin K. P. and A. Ghosal, "A soft-robotic end-effector for independently
actuating endoscopic catheters", ASME Journal of Mechanisms and Robotics (JMR-19-1015).
Every value is as printed in the paper (its units, its rounding).
:data:`PAPER` holds the results the report compares with; :data:`CONDITIONS`
the inputs of the paper's experiments (pressures, loads, lengths), so that
the report, the plots and the command line compute each case from the
conditions the paper states rather than from numbers typed into their code.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PaperValue", "Condition", "PAPER", "CONDITIONS", "paper", "condition"]


@dataclass(frozen=True)
class PaperValue:
    """One number of the paper.

    Attributes:
        key: the name the report looks it up by.
        label: what it is.
        value: as printed, in ``unit``.
        unit: the paper's unit.
        source: section, figure or table of the paper.
        reproducible: whether the model alone can give a comparable number
            (False for figures of merit against the paper's measurements).
        note: how softcath's number is obtained, or why it cannot be.
    """

    key: str
    label: str
    value: float
    unit: str
    source: str
    reproducible: bool = True
    note: str = ""


_PAPER = (
    # --- MPAM statics (section 3)
    PaperValue("mpam.free_contraction", "free contraction, 45 mm MPAM at 689.4 kPa", 7.6, "mm",
               "section 4.1 (numerical illustration), Table 1 row 1"),
    PaperValue("mpam.loaded_contraction", "contraction at 689.4 kPa under 1.69 N", 6.9, "mm",
               "section 4.1, Table 1 row 2"),
    PaperValue("mpam.max_contraction_pct", "maximum contraction, % of the MPAM's length", 20.0,
               "%", "section 3 (Fig. 3): 'about 20% of the length'",
               note="softcath: free contraction at the design's max pressure (827 kPa)"),
    PaperValue("mpam.stiffness_model", "stiffness of the actuated 45 mm MPAM at 758 kPa, "
               "paper's model", 0.94, "N/mm", "section 3.2, Fig. 8",
               note="softcath: tangent dF/dx at zero load (softcath.mpam.stiffness_curve)"),
    PaperValue("mpam.stiffness_measured", "same, measured", 0.63, "N/mm", "section 3.2, Fig. 8",
               note="softcath: the same model figure, compared with the measurement"),
    PaperValue("mpam.working_low", "lowest pressure of the working range", 137.0, "kPa",
               "abstract and section 1: 'by applying 137 kPa-827 kPa pressure'",
               note="softcath: the pressure at which one muscle alone first moves the tip "
                    "0.1 mm (the muscles elongate below their critical pressure, Fig. 3)"),
    PaperValue("mpam.rms_40", "model error, RMS of max contraction, 40 mm MPAM", 4.6, "%",
               "section 3.2, Fig. 6", reproducible=False,
               note="needs the paper's measured points, which are only in the figure; "
                    "softcath calibrate computes it for your own data"),
    PaperValue("mpam.rms_60", "model error, RMS of max contraction, 60 mm MPAM", 2.0, "%",
               "section 3.2, Fig. 7", reproducible=False,
               note="as above"),
    # --- Table 1 (section 4.1): R at 689.4 kPa, 15 segments
    PaperValue("table1.1.force", "Table 1 step 1: load F", 0.0, "N", "Table 1"),
    PaperValue("table1.1.contraction", "Table 1 step 1: contraction", 7.6, "mm", "Table 1"),
    PaperValue("table1.1.deflection", "Table 1 step 1: tip deflection", 22.8, "mm", "Table 1"),
    PaperValue("table1.1.force_star", "Table 1 step 1: F*", 1.69, "N", "Table 1"),
    PaperValue("table1.2.force", "Table 1 step 2: load F", 1.69, "N", "Table 1"),
    PaperValue("table1.2.contraction", "Table 1 step 2: contraction", 6.9, "mm", "Table 1"),
    PaperValue("table1.2.deflection", "Table 1 step 2: tip deflection", 20.4, "mm", "Table 1"),
    PaperValue("table1.2.force_star", "Table 1 step 2: F*", 1.51, "N", "Table 1"),
    PaperValue("table1.final.force", "Table 1 converged: load F", 1.51, "N", "Table 1 row 3"),
    PaperValue("table1.final.contraction", "Table 1 converged: contraction", 6.9, "mm",
               "Table 1 row 3"),
    PaperValue("table1.final.deflection", "Table 1 converged: tip deflection", 20.4, "mm",
               "Table 1 row 3"),
    PaperValue("fk.geometry_first", "tip deflection for l_a = 37.4 mm (geometry alone)", 22.8,
               "mm", "section 4.1",
               note="eq. (10) segment by segment for the paper's l_a, no MPAM model"),
    PaperValue("fk.geometry_final", "tip deflection for l_a = 38.1 mm (geometry alone)", 20.4,
               "mm", "section 4.1, Table 1, Fig. 15"),
    PaperValue("fk.vs_experiment", "forward kinematics against the measured pose, tip", 1.0,
               "mm", "section 4.1 (Fig. 15-18); abstract: at most 2 mm", reproducible=False,
               note="needs measured poses: softcath calibrate and softcath.vision compare "
                    "the model with your own"),
    # --- two muscles (section 4.1, Fig. 18)
    PaperValue("fig18.force_g", "equilibrium force, G at 689 kPa", 1.51, "N", "section 4.1"),
    PaperValue("fig18.force_r", "equilibrium force, R at 413 kPa", 1.17, "N", "section 4.1"),
    PaperValue("fig18.deflection_r", "tip deflection, one muscle at 413 kPa", 15.8, "mm",
               "section 4.1"),
    PaperValue("fig18.l_r", "direction cosine l_r of the resultant actuator", -0.17, "",
               "section 4.1, eq. (15)"),
    PaperValue("fig18.m_r", "direction cosine m_r of the resultant actuator", -0.70, "",
               "section 4.1, eq. (15)"),
    PaperValue("fig18.angle", "plane of bending, angle to the j axis", 13.3, "deg",
               "section 4.1"),
    # --- workspace (sections 2, 5.1, 5.3)
    PaperValue("ws.max_radial", "largest tip deflection from the axis at 827 kPa", 25.0, "mm",
               "section 5.1, Fig. 20 ('about 25 mm'); section 1"),
    PaperValue("ws.hemisphere", "radius of the hemisphere section the tip reaches", 45.0, "mm",
               "section 2; abstract ('approximately hemispherical region of 45 mm radius')",
               note="softcath: largest distance of the modelled tip from the base"),
    PaperValue("ws.tip_force", "largest lateral force at the tip", 0.2, "N",
               "section 5.3 (measured)",
               note="softcath: blocked tip force F_b a / L at 827 kPa (docs/sweeps.md)"),
    # --- inverse kinematics (section 5.2)
    PaperValue("ik.far_angle", "open-loop IK error at the farthest reach", 9.0, "deg",
               "section 5.2 (Fig. 23-24, measured)",
               note="softcath: the paper's method against the model's forward kinematics "
                    "(the model-side part of the error; the measured part needs the device)"),
    # --- solve times (Intel Pentium, 2.0 GHz)
    PaperValue("time.mpam", "MPAM model solve time", 0.04, "s", "section 3.2"),
    PaperValue("time.fk", "forward kinematics solve time", 0.6, "s", "section 4.1; section 6"),
)

#: The paper's results by key (:class:`PaperValue`).
PAPER: dict[str, PaperValue] = {v.key: v for v in _PAPER}


@dataclass(frozen=True)
class Condition:
    """An input of one of the paper's cases, in the paper's unit, and where it is stated."""

    key: str
    value: float
    unit: str
    source: str


_CONDITIONS = (
    Condition("p_100psi", 689.4, "kPa", "section 4.1 (100 psi), Table 1, Fig. 15, 17"),
    Condition("p_fig8", 758.0, "kPa", "section 3.2, Fig. 8 (110 psi)"),
    Condition("p_fig16", 551.6, "kPa", "Fig. 16 (80 psi)"),
    Condition("p_fig18_r", 413.0, "kPa", "section 4.1, Fig. 18"),
    Condition("p_max", 827.0, "kPa", "section 2 (120 psi), Fig. 20"),
    Condition("load_table1", 1.69, "N", "Table 1, section 4.1"),
    Condition("l_fig6", 40.0, "mm", "Fig. 6"),
    Condition("l_fig7", 60.0, "mm", "Fig. 7"),
    Condition("l_fig8", 45.0, "mm", "Fig. 8, section 2"),
    Condition("la_first", 37.4, "mm", "section 4.1 (45 - 7.6)"),
    Condition("la_final", 38.1, "mm", "section 4.1 (45 - 6.9)"),
)

#: The paper's stated inputs by key.
CONDITIONS: dict[str, Condition] = {c.key: c for c in _CONDITIONS}


def paper(key: str) -> PaperValue:
    """The paper's value called ``key``."""
    return PAPER[key]


def condition(key: str) -> float:
    """The value of the paper's stated input ``key``, in its unit (kPa, N, mm)."""
    return CONDITIONS[key].value
