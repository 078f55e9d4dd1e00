"""The paper's improved MPAM model (section 3.1, eq. (1)-(7)), closed by axial equilibrium.

The muscle is a thick-walled silicone tube (radii r_i, r_o, length l_0) in a
braided nylon sleeve of m strands, wound at theta_0, with an initial radial
gap delta between them (Fig. 4). softcath solves it as follows; every choice
the paper leaves open is marked *choice* and argued in ``docs/mpam-model.md``.

Tube: Lame's linear thick cylinder (eq. (1)-(2)). With inner pressure P,
outer (contact) pressure P_o and axial stress sigma_z,

    A = (P r_i^2 - P_o r_o^2) / (r_o^2 - r_i^2),   B = (P - P_o) r_i^2 r_o^2 / (r_o^2 - r_i^2),
    eps_z = c_3 = (sigma_z - 2 nu A) / E,
    eps_theta(r_o) = c_1 + c_2 / r_o^2 = ((1 - nu) A - nu sigma_z + (1 + nu) B / r_o^2) / E.

This is eq. (2) written with Young's modulus; c_2 and c_3 agree with the
printed ones, while the printed c_1 has ``+ P_o r_o^2`` where the Lame
solution has ``- P_o r_o^2`` (*choice*: the Lame sign).

Phase 1, elongation (eq. (3)-(4)). Until the tube touches the braid, P_o = 0
and the tube alone carries the end-plug force and the load:
sigma_z = P r_i^2 / (r_o^2 - r_i^2) + F / (pi (r_o^2 - r_i^2)) (the paper prints
F / (pi r_i^2); *choice*: the load spread over the wall's cross-section). The
slack braid follows the tube's length, so its radius is
(r_o + delta) sqrt(1 - cos^2 theta_0 (1 + c_3)^2) / sin theta_0 (eq. (4)).
Both strains are linear in P and F, so eq. (4) squared is a quadratic in P:
the critical pressure is in closed form (:meth:`ImprovedModel.critical_pressure`).
It is negative, i.e. the gap is closed without pressure, once the load alone
stretches the tube far enough.

Phase 2, contraction (eq. (5)-(7)). In contact, tube and braid share radius
and length. The braid's strands stretch by lambda = 1 + T / (E_nyl A_nyl)
under their tension T (eq. (6)'s braid elasticity), so

    l = lambda l_0 cos(theta) / cos(theta_0),   r = lambda (r_o + delta) sin(theta) / sin(theta_0).

For a trial angle theta these fix c_3 and eps_theta(r_o), and the Lame
equations give P_o and sigma_z (a 2x2 linear solve, done by hand). Axial
equilibrium of the end plug (*choice*: this closes the paper's unknown F_u)
gives the braid's tension on the deformed geometry,

    F_b = P pi r_i'^2 + F - sigma_z pi (r_o^2 - r_i^2) / (1 + c_3),
    r_i'^2 = r^2 - (r_o^2 - r_i^2) / (1 + c_3)   (incompressible wall),

and the helix statics of the braid its total radial force on the tube,
F_r = F_b (l / r) tan^2(theta) — with lambda = 1 exactly eq. (6)'s
(l_0 / (r_o + delta)) tan(theta) tan(theta_0). The contact area is eq. (7),

    S = chi(theta) 2 pi r (l_0 - 2 phi)(1 + c_3) + 2 pi (r_o + delta + r) phi (1 + c_3),

and the one equation left, P_o(theta) = F_r / S, is solved for theta.
``chi`` is the share of the cylinder in contact. The paper takes the share of
the braid's cross-over points, (sin 2 theta_min / sin 2 theta)^2 with
theta_min = asin(r_n m / (pi r_o)) / 2 (``contact="crossover"``); applied as
the tube's boundary pressure, that multiplies the braid's radial force on the
tube by 2 pi r l / S (about 1.7) and breaks the tube-braid force balance, so
the default is chi = 1 (``contact="full"``): the radial force is spread over
the whole cylinder, and eq. (7) keeps the end frustums. Frustum growth,
phi_hat = phi + F / kappa (section 3.2), enters S.

Two features follow. At the critical pressure the braid takes up the plug
force on the inflated bore, P pi (r_i'^2 - r_i^2), that the small-strain tube
did not carry, so the length steps (by -0.3 mm for the paper's muscle; the
"contact step"). And a large load at low pressure can squeeze the wall solid
(the bore closes at theta_lo): the contact equation then has no root above
theta_lo, and the muscle is held there (the "rod limit", :func:`rod_load`).

Load path (*choice*, ``MuscleGeometry.braid_friction``). A frictionless braid
in equilibrium is as compliant as the ideal model (about 0.16 N/mm here) and
can hold at most P dV/dl, about 0.9 N at 6.9 mm and 689.4 kPa: Table 1's
6.9 mm under 1.69 N is out of reach of any conservative model of this muscle.
The paper's F_u contains "static friction"; softcath models it as a friction
capacity F_mu = mu F_r (F_r of the unloaded state at that pressure) that
holds the braid angle. A load F applied at a fixed pressure is carried, up to
F_mu, by stretching strands and tube at that angle, with stiffness
k_s = (m A_nyl E_nyl cos(theta) + E A_sil) / l (eq. (6)'s parallel
strand-tube path); beyond F_mu the braid slips and the rest, F - F_mu, is
taken by the equilibrium above. With mu = 0 the model is the frictionless
equilibrium.

Two implementations of the same equations share :mod:`.equations`: a plain
scalar one (``math`` and ``scipy.optimize.brentq``, the reference) and a
vectorized one (numpy and :func:`softcath.mpam._base.bracket_solve`); the tests
hold them together.

The modules: :mod:`.equations` (the paper's equations and the constants of one
muscle), :mod:`.model` (:class:`ImprovedModel`, the solver), :mod:`.table`
(its fast table).
"""

from .equations import CONTACT_LAWS, rod_load, stuck_stiffness
from .model import ImprovedModel

__all__ = ["ImprovedModel", "CONTACT_LAWS", "stuck_stiffness", "rod_load"]
