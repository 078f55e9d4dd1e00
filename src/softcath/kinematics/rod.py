"""The ``rod`` backbone model: a Cosserat rod with three guided, length-dependent tendons.

The inner spring is a rod clamped at the base (section 2), of bending
rigidity EI (``design.flexural_rigidity``), torsional rigidity GJ and axial
rigidity EA (``design.torsional_rigidity``, ``design.axial_rigidity``; shear
is neglected: a Kirchhoff rod that may shorten). The outer spring's coils
hold every muscle at the offset ``a`` in the cross-section at its angle
(R 307.5, G 219, B 75 deg, section 4) over the guided length ``l0`` (45 mm):
each MPAM is a tendon routed parallel to the backbone and attached at the end
of the guided part, the standard tendon-robot statics of D. C. Rucker and
R. J. Webster III, "Statics and dynamics of continuum robots with general
tendon routing and external loading", IEEE Trans. Robotics 27(6), 2011. Past
the guided part a rigid link of ``design.tip_link_length`` (the holder and
catheter, section 4.1: the tip "extends up to 55 mm") carries the catheter
tip.

Statics. Cut the rod at arc length ``s``; everything distal to the cut (rod,
tendons, tip link) is in equilibrium under the external tip wrench
``(F, M)`` at the catheter tip, the rod's internal force and moment ``n, m``
and the tendons' tensions ``tau_i`` along their tangents ``t_i`` at the cut
(the tendon-rod contact forces are internal to that body):

    n(s) = F - sum_i tau_i t_i(s)
    m(s) = M + (p_tip - p(s)) x F - sum_i tau_i (R(s) r_i) x t_i(s)

with ``r_i`` the muscle's offset in the body frame and, for a tendon routed
straight in the body frame, ``t_i = R (v + u x r_i) / |v + u x r_i|``. The
constitutive law closes it: ``R^T m = diag(EI, EI, GJ) u`` and
``(R^T n)_3 = EA eps`` (``v = (0, 0, 1 + eps)``). Each tension is the MPAM
law's force at the muscle's length, ``tau_i = F_i(P_i, L_i)`` with
``L_i = (l_m / l0) int |v + u x r_i| ds`` (:mod:`.tendons`), so the three
tendons and the rod are solved together, pressurised or passive.

Without an external wrench every term of the body-frame balance depends on
the local strains only, so the solution has uniform strains: the backbone is
a circular arc (a helix if it twisted, which three parallel tendons never
make it do) of curvature ``|u| = a |sum tau_i e_i| / EI`` to first order in
``a |u|`` (e_i the muscle's direction) and axial strain
``eps = -sum tau_i / EA``. :func:`solve_uniform` solves those seven
equations for any number of pressure triples at once; :func:`solve_rod`
solves the discretised rod (piecewise-constant strains, each element
integrated exactly) for any wrench, and equals the uniform solution without
one. Tests compare both with PyElastica.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..design import EndEffectorDesign
from ..errors import InputError, check_choice, check_range
from .inputs import check_pressures
from .placement import resultant_direction
from .result import PoseResult
from .tendons import TendonLaw, tendon_law

__all__ = ["RodState", "solve_rod", "solve_uniform", "arc_pose", "rod_law", "ROD_ELEMENTS",
           "DEFAULT_ROD_TOLERANCE", "check_wrench"]

#: Elements of the discretised reference rod (the PyElastica comparison and the
#: discretisation study in docs/kinematics.md show 40 is well converged).
ROD_ELEMENTS = 40
#: Stop when the force, moment (divided by a) and tension balances are below this (N).
DEFAULT_ROD_TOLERANCE = 1e-9
_E3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class RodState:
    """Uniform-strain solutions for rows of pressure triples (leading shape ``(N,)``)."""

    pressures: np.ndarray    #: (N, 3) Pa
    curvature: np.ndarray    #: (N, 3) body-frame curvature and twist u (1/m)
    strain: np.ndarray       #: (N,) axial strain eps (negative: shortened)
    tensions: np.ndarray     #: (N, 3) N, each muscle's tension
    fibre_lengths: np.ndarray  #: (N, 3) m, each muscle's length over the guided part
    converged: np.ndarray    #: (N,)
    residual: np.ndarray     #: (N,) N, largest balance error
    iterations: int


def rod_law(design: EndEffectorDesign, mpam_model: str | None = None) -> TendonLaw:
    """The tendon law of the design's muscle: ``mpam_model`` or the design's own law."""
    return tendon_law(design.muscle, design.muscle.law if mpam_model is None else mpam_model)


def check_wrench(tip_force_n=None, tip_moment_nm=None) -> tuple[np.ndarray, np.ndarray]:
    """An external tip force (N) and moment (N m) in the base frame, each (3,) and finite."""
    out = []
    for name, value, unit in (("tip force", tip_force_n, "N"),
                              ("tip moment", tip_moment_nm, "N m")):
        if value is None:
            out.append(np.zeros(3))
            continue
        v = np.asarray(value, dtype=float)
        if v.shape != (3,):
            raise InputError(f"{name} needs 3 components (x, y, z) in {unit}, got shape "
                             f"{v.shape}")
        out.append(np.asarray(check_range(name, v, unit, None, None), dtype=float))
    return out[0], out[1]


# --------------------------------------------------------------------------- geometry

def _offsets(design: EndEffectorDesign) -> np.ndarray:
    """(3, 3) body-frame offsets r_i = a (cos phi_i, sin phi_i, 0) of R, G, B."""
    ang = np.asarray(design.muscle_angles)
    return design.muscle_offset * np.stack([np.cos(ang), np.sin(ang), np.zeros(3)], axis=-1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis (numpy's ``cross`` costs ten times more on small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _exp_coefficients(u: np.ndarray, s):
    """Coefficients of ``exp(s u^)`` and of its integral for body strains ``u`` (…, 3).

    ``exp(s u^) = I + a1 u^ + a2 u^2`` and ``int_0^s exp(x u^) dx = s I + b1 u^ + b2 u^2``
    (Rodrigues), with series near ``|u| s = 0``.
    """
    th2 = np.sum(u * u, axis=-1)
    th = np.sqrt(th2)
    x = th * s
    small = x < 1e-3
    safe = np.where(small, 1.0, th)
    safe2 = safe * safe
    s2 = s * s
    x2 = x * x
    a1 = np.where(small, s * (1 - x2 / 6), np.sin(x) / safe)
    a2 = np.where(small, s2 * (0.5 - x2 / 24), (1 - np.cos(x)) / safe2)
    b2 = np.where(small, s2 * s * (1 / 6 - x2 / 120), (s - np.sin(x) / safe) / safe2)
    return a1, a2, a2, b2


#: hat(u) = u @ _HAT (reshaped to 3 x 3): the skew matrix of u as one product.
_HAT = np.array([[0, 0, 0, 0, 0, -1, 0, 1, 0],
                 [0, 0, 1, 0, 0, 0, -1, 0, 0],
                 [0, -1, 0, 1, 0, 0, 0, 0, 0]], dtype=float)


def _exp_and_chord(u: np.ndarray, v: np.ndarray, s) -> tuple[np.ndarray, np.ndarray]:
    """Rotation ``exp(s u^)`` (…, 3, 3) and displacement ``int_0^s exp(x u^) v dx`` (…, 3)."""
    a1, a2, b1, b2 = _exp_coefficients(u, s)
    # exp(s u^) = I + a1 u^ + a2 u^2 with u^2 = u u^T - |u|^2 I (Rodrigues).
    shape = np.broadcast_shapes(u.shape, np.shape(s) + (1,))
    uu = np.broadcast_to(u, shape)
    hat = (uu @ _HAT).reshape(shape[:-1] + (3, 3))
    outer = uu[..., :, None] * uu[..., None, :]
    th2 = np.sum(uu * uu, axis=-1)
    rot = a1[..., None, None] * hat + a2[..., None, None] * outer
    rot += ((1.0 - a2 * th2)[..., None, None]) * np.eye(3)
    uv = _cross(u, v)
    chord = np.asarray(s)[..., None] * v + b1[..., None] * uv + b2[..., None] * _cross(u, uv)
    return rot, chord


def _prefix_products(rot: np.ndarray) -> np.ndarray:
    """``R_k = rot_0 rot_1 ... rot_{k-1}`` for k = 0..n, (n+1, 3, 3), by a log-depth scan."""
    n = rot.shape[0]
    out = np.empty((n + 1, 3, 3))
    out[0] = np.eye(3)
    out[1:] = rot
    d = 1
    while d < n:
        # Hillis-Steele: after this step out[k] holds the product of up to 2d factors.
        out[d + 1:] = out[1:n + 1 - d] @ out[d + 1:]
        d *= 2
    return out


def _integrate(u: np.ndarray, eps: np.ndarray, h: float):
    """Frames and positions of a rod of piecewise-constant strains (each element exact).

    ``u`` (n, 3), ``eps`` (n,). Returns node frames (n+1, 3, 3), node positions
    (n+1, 3), element-midpoint frames (n, 3, 3) and positions (n, 3).
    """
    n = u.shape[0]
    v = np.zeros((n, 3))
    v[:, 2] = 1.0 + eps
    rot2, chord2 = _exp_and_chord(np.concatenate([u, u]), np.concatenate([v, v]),
                                  np.repeat([h, 0.5 * h], n))
    rot, rot_h, chord, chord_h = rot2[:n], rot2[n:], chord2[:n], chord2[n:]
    frames = _prefix_products(rot)
    lead = frames[:-1]
    steps = (lead @ np.concatenate([chord, chord_h], axis=1).reshape(n, 2, 3).transpose(
        0, 2, 1))                                             # (n, 3, 2)
    pos = np.zeros((n + 1, 3))
    np.cumsum(steps[:, :, 0], axis=0, out=pos[1:])
    mid_frames = lead @ rot_h
    mid_pos = pos[:-1] + steps[:, :, 1]
    return frames, pos, mid_frames, mid_pos


# --------------------------------------------------------------------------- uniform strain

def _compliance(design: EndEffectorDesign) -> np.ndarray:
    """(3, 3) ``A`` with the uniform arc's fibre lengths ``L_i = l0 (1 - sum_j A_ij tau_j)``.

    Without twist ``u x r_i`` is axial, so the tendons' tangents are the
    backbone's: ``m = -sum tau_j r_j x e3`` and ``eps = -sum tau_j / EA``
    exactly, and ``L_i = l0 (1 + eps + (u x r_i)_3)`` gives
    ``A_ij = 1/EA + a^2 cos(phi_i - phi_j) / EI``.
    """
    ang = np.asarray(design.muscle_angles)
    a = design.muscle_offset
    return (1.0 / design.axial_rigidity
            + a * a / design.flexural_rigidity * np.cos(ang[:, None] - ang[None, :]))


def _arc_strains(design: EndEffectorDesign, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body curvature (N, 3) and axial strain (N,) of the arc that tensions ``tau`` (N, 3) hold."""
    r = _offsets(design)
    u = np.zeros(tau.shape)
    u[:, 0] = -(tau @ r[:, 1]) / design.flexural_rigidity   # m = -sum tau_j (r_j2, -r_j1, 0)
    u[:, 1] = (tau @ r[:, 0]) / design.flexural_rigidity
    return u, -tau.sum(axis=1) / design.axial_rigidity


def _uniform_tensions(design: EndEffectorDesign, law: TendonLaw, p: np.ndarray,
                      free: np.ndarray | None, tolerance: float, max_iterations: int):
    """Newton's method on the three tensions of the uniform arc, rows (N, 3) at once.

    ``tau = F(P, L(tau))`` with ``L`` linear in ``tau`` (:func:`_compliance`),
    so the Jacobian is ``I + rho l0 diag(F') A`` (``rho = l_m / l0``), which
    is never singular (``F' >= 0``, ``A`` positive semi-definite); a step that
    does not lower the largest residual is halved. Returns tensions, fibre
    lengths over the guided part, the residual (N) and the iterations.
    """
    rows = p.shape[0]
    l0 = design.backbone_length
    ratio = design.muscle.length / l0
    comp = _compliance(design)
    eye = np.eye(3)

    def evaluate(tau, idx):
        lengths = l0 * (1.0 - tau @ comp)
        t, slope = law.tension_and_slope(p[idx], lengths * ratio,
                                         None if free is None else free[idx])
        return t - tau, slope, lengths

    tau = law.tension(p, np.full(p.shape, design.muscle.length), free)
    res, slope, lengths = evaluate(tau, np.arange(rows))
    err = np.max(np.abs(res), axis=1)
    active = np.flatnonzero(err > tolerance)
    it = 0
    while active.size and it < max_iterations:
        it += 1
        ta, ra, ea = tau[active], res[active], err[active]
        jac = eye + (l0 * ratio) * slope[active][:, :, None] * comp[None, :, :]
        step = np.linalg.solve(jac, ra[..., None])[..., 0]
        lam = np.ones(active.size)
        tn = ta + step
        rn, sn, ln = evaluate(tn, active)
        en = np.max(np.abs(rn), axis=1)
        for _ in range(8):
            worse = en > ea
            if not np.any(worse):
                break
            lam = np.where(worse, 0.5 * lam, lam)
            sub = np.flatnonzero(worse)
            tn[sub] = ta[sub] + lam[sub, None] * step[sub]
            rn[sub], sn[sub], ln[sub] = evaluate(tn[sub], active[sub])
            en[sub] = np.max(np.abs(rn[sub]), axis=1)
        tau[active], res[active], slope[active], lengths[active] = tn, rn, sn, ln
        err[active] = en
        active = active[en > tolerance]
    return tau, lengths, err, it


def solve_uniform(design: EndEffectorDesign, pressures_pa, *, mpam_model: str | None = None,
                  tolerance: float = DEFAULT_ROD_TOLERANCE, max_iterations: int = 60
                  ) -> RodState:
    """The rod without an external wrench: uniform strains, rows of pressures (N, 3).

    The seven balances (curvature and twist, axial strain, three tensions)
    reduce exactly to three: the twist is zero, curvature and strain are
    linear in the tensions (:func:`_arc_strains`), and the tensions solve
    ``tau = F(P, L(tau))`` by Newton's method (:func:`_uniform_tensions`), all
    rows at once. Exact for the continuous rod (no discretisation): the arc of
    :func:`arc_pose`.
    """
    p = np.atleast_2d(check_pressures(design, pressures_pa))
    law = rod_law(design, mpam_model)
    tau, lengths, err, it = _uniform_tensions(design, law, p, law.slack_lengths(p), tolerance,
                                              max_iterations)
    u, eps = _arc_strains(design, tau)
    return RodState(pressures=p, curvature=u, strain=eps, tensions=tau, fibre_lengths=lengths,
                    converged=err <= tolerance, residual=err, iterations=it)


def arc_pose(design: EndEffectorDesign, curvature: np.ndarray, strain: np.ndarray,
             nodes: int | None = None):
    """Backbone, muscles, tip frame and catheter tip of uniform strains (rows (N, 3), (N,)).

    Returns ``backbone`` (N, k, 3) at ``k = nodes`` equally spaced points
    (default ``design.segments + 1``), ``muscles`` (N, 3, k, 3), ``tip`` (N, 3),
    ``tangent`` (N, 3) and ``catheter_tip`` (N, 3), in closed form.
    """
    u = np.atleast_2d(curvature)
    eps = np.atleast_1d(strain)
    k = design.segments + 1 if nodes is None else int(nodes)
    s = np.linspace(0.0, design.backbone_length, k)
    v = np.zeros_like(u)
    v[:, 2] = 1.0 + eps
    rot, chord = _exp_and_chord(u[:, None, :], np.broadcast_to(v[:, None, :], (u.shape[0], k, 3)),
                                s[None, :])
    r = _offsets(design)
    muscles = chord[:, None, :, :] + np.einsum("nkij,mj->nmki", rot, r)
    tangent = rot[:, -1, :, 2]
    tip = chord[:, -1]
    catheter = tip + design.tip_link_length * tangent
    return chord, muscles, tip, tangent, catheter


# --------------------------------------------------------------------------- discretised rod

def _rod_map(design, law, x, h, force, moment):
    """One pass of the discretised rod's balance; ``x`` = (u (n, 3), eps (n,), tau (3,)).

    ``law(mpam_lengths) -> tensions`` at the solve's pressures."""
    n = (x.size - 3) // 4
    u = x[:3 * n].reshape(n, 3)
    eps = x[3 * n:4 * n]
    tau = x[4 * n:]
    if force is None:
        # No external wrench: every balance is local to its element, the pose is
        # not needed until the end (the uniform-strain property of the module doc).
        frames = pos = cat = None
    else:
        frames, pos, mid_frames, mid_pos = _integrate(u, eps, h)
    r = _offsets(design)
    v = np.zeros((n, 3))
    v[:, 2] = 1.0 + eps
    w = v[:, None, :] + _cross(u[:, None, :], r[None, :, :])      # (n, muscle, 3)
    wn = np.linalg.norm(w, axis=-1)
    what = w / wn[..., None]
    lengths = h * wn.sum(axis=0)
    m_body = -np.einsum("i,kij->kj", tau, _cross(r[None, :, :], what))
    n_body = -np.einsum("i,kij->kj", tau, what)
    if force is not None:
        cat = pos[-1] + design.tip_link_length * frames[-1][:, 2]
        m_ext = moment + _cross(cat - mid_pos, force)              # (n, 3) base frame
        m_body += np.einsum("kji,kj->ki", mid_frames, m_ext)
        n_body += np.einsum("kji,j->ki", mid_frames, force)
    out = np.empty_like(x)
    ui = out[:3 * n].reshape(n, 3)
    ui[:, :2] = m_body[:, :2] / design.flexural_rigidity
    ui[:, 2] = m_body[:, 2] / design.torsional_rigidity
    out[3 * n:4 * n] = n_body[:, 2] / design.axial_rigidity
    out[4 * n:] = law(lengths * design.muscle.length / design.backbone_length)
    return out, (frames, pos, lengths, cat)


def _anderson(fn, x0, scale, tolerance, max_iterations, memory=8):
    """Fixed point ``x = fn(x)`` by Anderson acceleration (Walker & Ni, SIAM J. Numer.
    Anal. 49, 2011); ``scale`` turns differences into newtons for the stopping rule."""
    x = x0
    df, dg = [], []
    f_prev = g_prev = None
    err = math.inf
    extra = None
    for it in range(1, max_iterations + 1):
        g, extra = fn(x)
        f = (g - x) * scale
        err = float(np.max(np.abs(f)))
        if err <= tolerance:
            return g, extra, True, err, it
        if f_prev is not None:
            df.append(f - f_prev)
            dg.append(g - g_prev)
            if len(df) > memory:
                df.pop(0)
                dg.pop(0)
        f_prev, g_prev = f, g
        if df:
            dfm = np.stack(df, axis=1)
            gamma = np.linalg.lstsq(dfm, f, rcond=None)[0]
            x = g - np.stack(dg, axis=1) @ gamma
        else:
            x = g
    g, extra = fn(x)
    err = float(np.max(np.abs((g - x) * scale)))
    return g, extra, err <= tolerance, err, max_iterations


def _start(design: EndEffectorDesign, law: TendonLaw, p: np.ndarray, free: np.ndarray | None,
           n: int, start: str, tolerance: float) -> np.ndarray:
    """The iteration's first ``x = (u (n, 3), eps (n,), tau (3,))``; ``free`` as
    :meth:`TendonLaw.slack_lengths` gives it.

    ``"arc"``: the uniform arc of the same pressures (:func:`_uniform_tensions`;
    the discretised rod's solution without a wrench, so that solve then only
    checks it, and the unloaded pose a wrench's first load step starts from);
    ``"straight"``: the straight rod with each muscle's tension at its rest
    length (the start that assumes nothing, kept to test the iteration).
    """
    x = np.zeros(4 * n + 3)
    if start == "straight":
        x[4 * n:] = law.tension(p, np.full(3, design.muscle.length), free)
        return x
    tau = _uniform_tensions(design, law, p[None, :], None if free is None else free[None, :],
                            tolerance, 60)[0]
    u, eps = _arc_strains(design, tau)
    x[:3 * n] = np.tile(u[0], n)
    x[3 * n:4 * n] = eps[0]
    x[4 * n:] = tau[0]
    return x


def solve_rod(design: EndEffectorDesign, pressures_pa, *, tip_force_n=None,
              tip_moment_nm=None, elements: int = ROD_ELEMENTS, mpam_model: str | None = None,
              tolerance: float = DEFAULT_ROD_TOLERANCE, max_iterations: int = 400,
              load_steps: int | None = None, start: str = "arc") -> PoseResult:
    """The discretised rod for one pressure triple (3,) or rows (N, 3) and a tip wrench.

    ``tip_force_n``/``tip_moment_nm``: external force (N) and moment (N m) on
    the catheter tip, base frame. ``elements``: rod elements over the guided
    length (strains constant in each, integrated exactly). ``mpam_model``:
    the tendon law (default ``design.muscle.law``). The balances of every
    element and the three tensions are solved together by Anderson-accelerated
    fixed-point iteration from ``start`` (:func:`_start`: the uniform arc, or
    ``"straight"``); a tip wrench is applied in ``load_steps`` increments,
    each step starting from the last (default: the whole wrench at once, then
    4 and 16 steps if that does not converge).
    Converged means every balance below ``tolerance`` (N; moments divided by
    ``a``), whatever the start.
    """
    if isinstance(elements, bool) or not isinstance(elements, (int, np.integer)) \
            or not 1 <= elements <= 2000:
        raise InputError(f"rod elements must be a whole number in [1, 2000], got {elements!r}")
    check_choice("rod start", start, ("arc", "straight"))
    force, moment = check_wrench(tip_force_n, tip_moment_nm)
    p = check_pressures(design, pressures_pa)
    if p.ndim == 2:
        rows = [solve_rod(design, row, tip_force_n=force, tip_moment_nm=moment,
                          elements=elements, mpam_model=mpam_model, tolerance=tolerance,
                          max_iterations=max_iterations, load_steps=load_steps, start=start)
                for row in p]
        return _stack(rows, p)
    law = rod_law(design, mpam_model)
    n = int(elements)
    h = design.backbone_length / n
    free = law.slack_lengths(p)
    a = design.muscle_offset
    scale = np.concatenate([np.tile([design.flexural_rigidity / a, design.flexural_rigidity / a,
                                     design.torsional_rigidity / a], n),
                            np.full(n, design.axial_rigidity), np.ones(3)])

    def tension(lengths):
        return law.tension(p, lengths, free)

    x0 = _start(design, law, p, free, n, start, tolerance)
    wrenched = bool(np.any(force) or np.any(moment))
    if load_steps is not None:
        plans = (max(1, int(load_steps)),)
    else:
        # From the unloaded arc the whole wrench usually converges in one step
        # (12-17 iterations for 0.05-0.2 N); finer steps only when it does not.
        plans = (1, 4, 16) if wrenched else (1,)
    conv, err, extra = False, math.inf, None
    for steps in plans:
        x = x0
        for k in range(1, steps + 1):
            f_k, m_k = (force * k / steps, moment * k / steps) if wrenched else (None, None)
            x, extra, conv, err, _ = _anderson(
                lambda xx, f_k=f_k, m_k=m_k: _rod_map(design, tension, xx, h, f_k, m_k),
                x, scale, tolerance, max_iterations)
        if conv:
            break
    u = x[:3 * n].reshape(n, 3)
    tau = x[4 * n:]
    lengths = extra[2]
    frames, pos, _, _ = _integrate(u, x[3 * n:4 * n], h)
    cat = pos[-1] + design.tip_link_length * frames[-1][:, 2]
    r = _offsets(design)
    muscles = pos[None, :, :] + np.einsum("kij,mj->mki", frames, r)
    return _result(design, p, pos, muscles, frames[-1][:, 2], cat, tau, lengths,
                   conv, err, method="reference", segments=n, curvature=u)


def _result(design, p, backbone, muscles, tangent, catheter, tau, lengths, converged, residual,
            method, segments, curvature=None) -> PoseResult:
    """A :class:`PoseResult` of the rod model (one triple or rows)."""
    tip = backbone[..., -1, :]
    top = np.array([0.0, 0.0, design.backbone_length])
    mpam = lengths * design.muscle.length / design.backbone_length
    dirs = _offsets(design)[:, :2] / design.muscle_offset
    return PoseResult(
        pressures_pa=p, tip_m=tip, tangent=tangent,
        deflection_m=np.linalg.norm(tip - top, axis=-1), backbone_m=backbone, muscles_m=muscles,
        converged=np.asarray(converged), bending_plane=resultant_direction(design, tau),
        forces_n=tau, contractions_m=design.muscle.length - mpam, method=method,
        segments=segments, combine="rod", equivalent_force_n=np.linalg.norm(tau @ dirs, axis=-1),
        at_limit=np.zeros(np.shape(converged), dtype=bool), model="rod",
        fibre_lengths_m=lengths, mpam_lengths_m=mpam, residual=np.asarray(residual),
        catheter_tip_m=catheter)


def _stack(rows: list[PoseResult], p: np.ndarray) -> PoseResult:
    def st(name):
        return np.array([np.asarray(getattr(r, name)) for r in rows])

    first = rows[0]
    return PoseResult(
        pressures_pa=p, tip_m=st("tip_m"), tangent=st("tangent"), deflection_m=st("deflection_m"),
        backbone_m=st("backbone_m"), muscles_m=st("muscles_m"), converged=st("converged"),
        bending_plane=st("bending_plane"), forces_n=st("forces_n"),
        contractions_m=st("contractions_m"),
        method=first.method, segments=first.segments, combine=first.combine,
        equivalent_force_n=st("equivalent_force_n"), at_limit=st("at_limit"), model="rod",
        fibre_lengths_m=st("fibre_lengths_m"), mpam_lengths_m=st("mpam_lengths_m"),
        residual=st("residual"), catheter_tip_m=st("catheter_tip_m"))


def uniform_result(design: EndEffectorDesign, state: RodState, nodes: int | None = None,
                   polylines: bool = True, single: bool = False) -> PoseResult:
    """The :class:`PoseResult` of :func:`solve_uniform`'s rows (one pose with ``single``)."""
    back, musc, tip, tangent, cat = arc_pose(design, state.curvature, state.strain, nodes)
    res = _result(design, state.pressures, back, musc, tangent, cat, state.tensions,
                  state.fibre_lengths, state.converged, state.residual, method="uniform",
                  segments=back.shape[1] - 1)
    if single:
        res = _row(res, 0)
    if not polylines:
        res.backbone_m = None
        res.muscles_m = None
    return res


def _row(res: PoseResult, i: int) -> PoseResult:
    def one(v):
        return v[i] if isinstance(v, np.ndarray) and v.ndim >= 1 else v

    return PoseResult(**{k: one(getattr(res, k)) if k not in ("method", "segments", "combine",
                                                             "model", "equilibria")
                         else getattr(res, k) for k in res.__dataclass_fields__})
