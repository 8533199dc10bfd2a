"""The restitution a head-on contact really has when the dashpot's m* is not the true reduced mass.

The contact law (contact.py, LIGGGHTS hertz) sizes the normal dashpot from the input
restitution e and the effective mass m* the law is given:
gamma_n = -2 sqrt(5/6) beta sqrt(S_n m*), beta = ln e / sqrt(ln^2 e + pi^2). Against the
prescribed vibrating layer the law is given m* = m/2 (``scene.wall.layer_mass:
particle``, LIGGGHTS' ``fix move`` on atoms) while the layer is not moved by the contact,
so the free sphere's true reduced mass is m: the dashpot is too weak by sqrt(2) and the
rebound comes out higher than e. Nondimensionalised by the impact speed and the
true mass (overlap u, time s), the normal motion of a head-on contact is

    u'' = -(u^(3/2) + c u^(1/4) u'),   u(0) = 0, u'(0) = 1,   c = sqrt(5 rho) |beta|,

with rho = m*_law / m*_true; the outgoing speed |u'| at u = 0 is the effective restitution,
independent of the impact speed, stiffness and size. ``limit_force`` clips the bracket
at zero (no attractive force), as the law does. For rho = 1 and no clipping the ODE
returns the input e (to 1e-10 with a tight scipy solver, e = 0.01 ... 0.99, see
tests/test_layer_contact.py), and for any rho it equals the closed form
exp(pi beta' / sqrt(1 - beta'^2)) with beta' = sqrt(rho) beta, checked the same way.
"""
from __future__ import annotations

import functools
import math

#: m*_law / m*_true of a sphere-layer contact: 'particle' gives the law m/2 against a true m
LAYER_MASS_RATIO = {"particle": 0.5, "infinite": 1.0}


def beta(e: float) -> float:
    """LIGGGHTS' damping parameter ln e / sqrt(ln^2 e + pi^2) [-] (<= 0) of a restitution e in (0, 1]."""
    le = math.log(e)
    return le / math.sqrt(le * le + math.pi**2)


def closed_form(e: float, mass_ratio: float) -> float:
    """exp(pi beta' / sqrt(1 - beta'^2)), beta' = sqrt(mass_ratio) beta(e): the effective
    restitution without force clipping (equal to :func:`effective_restitution` to ~1e-10)."""
    b = math.sqrt(mass_ratio) * beta(e)
    return math.exp(math.pi * b / math.sqrt(1.0 - b * b))


@functools.lru_cache(maxsize=64)
def effective_restitution(e: float, mass_ratio: float = 1.0, limit_force: bool = False, steps: int = 4000) -> float:
    """Rebound speed over impact speed [-] of a head-on Hertz-dashpot contact whose dashpot
    was sized for restitution ``e`` with m*_law = ``mass_ratio`` x m*_true.

    Classical RK4 on the dimensionless ODE of the module docstring with the step
    h = 4 / ``steps`` (the elastic contact lasts ~3.2 dimensionless units, a damped one less);
    the end is located by linear interpolation between the last two steps. Pure python,
    ~4 ms, cached. Accurate to ~1e-5 against a tight scipy solve (the
    u^(1/4) damping is not smooth at the contact's ends, which limits RK4's order there).
    """
    if e >= 1.0:
        return 1.0
    c = math.sqrt(5.0 * mass_ratio) * abs(beta(e))
    h = 4.0 / steps

    def acc(u, w):
        up = u if u > 0.0 else 0.0
        a = up ** 1.5 + c * up ** 0.25 * w     # repulsive force per true mass (w: approach rate)
        if limit_force and a < 0.0:
            a = 0.0
        return -a

    u, w = 0.0, 1.0
    for _ in range(10 * steps):               # a contact never lasts 40 units: a bound, not a setting
        k1u, k1w = w, acc(u, w)
        k2u, k2w = w + 0.5 * h * k1w, acc(u + 0.5 * h * k1u, w + 0.5 * h * k1w)
        k3u, k3w = w + 0.5 * h * k2w, acc(u + 0.5 * h * k2u, w + 0.5 * h * k2w)
        k4u, k4w = w + h * k3w, acc(u + h * k3u, w + h * k3w)
        un = u + h / 6.0 * (k1u + 2 * k2u + 2 * k3u + k4u)
        wn = w + h / 6.0 * (k1w + 2 * k2w + 2 * k3w + k4w)
        if un <= 0.0 and wn < 0.0:
            f = u / (u - un)                   # fraction of the step at which u crosses 0
            return -(w + f * (wn - w))
        u, w = un, wn
    raise RuntimeError("effective_restitution: the contact did not end")


def layer_restitution(cfg) -> tuple[float, float, str]:
    """(input e, effective e of a head-on rebound off the prescribed layer, layer_mass) of a
    Config (or its :class:`~vigs_jax.config.Sections`)."""
    s = getattr(cfg, "sections", cfg)
    e = s.material.restitution
    mode = s.scene.wall.layer_mass
    return e, effective_restitution(e, LAYER_MASS_RATIO[mode], s.scene.limit_force), mode


def layer_line(cfg) -> str:
    """One line for ``vigs validate``: the layer's effective restitution, or '' without a layer."""
    s = getattr(cfg, "sections", cfg)
    if not s.scene.wall.enabled:
        return ""
    e, eff, mode = layer_restitution(s)
    why = "as LIGGGHTS: m* = m/2 against a prescribed layer" if mode == "particle" else "m* = m"
    clip = ", limit_force on" if s.scene.limit_force else ""
    return (f"  layer contacts: input e = {e:g}, effective e against the prescribed layer = {eff:.3f} "
            f"(layer_mass: {mode}, {why}{clip}; head-on, docs/layer_contact.md)")
