"""The contact law, once: LIGGGHTS ``gran model hertz tangential history rolling_friction {cdt|epsd2}``.

Every contact of the scene (sphere-sphere, sphere-layer sphere, sphere-side wall,
sphere-lid) goes through :func:`contact_forces`; walls differ only in their
effective radius/mass and in having no spin. Formulas and their order follow the
LIGGGHTS-PUBLIC sources (normal_model_hertz.h, tangential_model_history.h,
rolling_model_cdt.h, rolling_model_epsd2.h, surface_model_default.h); the
references below quote them.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

SQRT_FIVE_SIXTHS = math.sqrt(5.0 / 6.0)


class Material(NamedTuple):
    """Effective material constants of one contact pair type (traced scalars).

    y_eff: 1/Y* = (1-nu_i^2)/Y_i + (1-nu_j^2)/Y_j [Pa].
    g_eff: 1/G* = 2(2-nu_i)(1+nu_i)/Y_i + 2(2-nu_j)(1+nu_j)/Y_j [Pa].
    beta: ln(e)/sqrt(ln(e)^2 + pi^2) [-] (<= 0).
    mu, mu_r: sliding and rolling friction coefficients [-].
    """

    y_eff: jnp.ndarray
    g_eff: jnp.ndarray
    beta: jnp.ndarray
    mu: jnp.ndarray
    mu_r: jnp.ndarray


def material(youngs, poisson, restitution, friction, rolling_friction) -> Material:
    """Effective constants for two bodies of the same material (spheres and walls)."""
    y_eff = youngs / (2.0 * (1.0 - poisson**2))
    g_eff = youngs / (4.0 * (2.0 - poisson) * (1.0 + poisson))
    ln_e = jnp.log(restitution)
    beta = ln_e / jnp.sqrt(ln_e**2 + jnp.pi**2)
    return Material(y_eff, g_eff, beta, friction, rolling_friction)


def _safe_norm(v, axis=-1):
    """|v| with a finite gradient at v = 0 (double-where)."""
    sq = jnp.sum(v * v, axis=axis)
    nz = sq > 0
    return jnp.where(nz, jnp.sqrt(jnp.where(nz, sq, 1.0)), 0.0), nz


def _dot(a, b):
    return jnp.sum(a * b, axis=-1)


class ContactOut(NamedTuple):
    """Per-contact results, shapes (M, 3) unless noted.

    force_i: force on body i [N] (body j gets -force_i).
    torque_i, torque_j: torques on i and j [N m].
    shear: updated tangential history xi [m].
    roll: updated rolling-torque history [N m] (EPSD2), or None.
    touching: (M,) bool, overlap > 0.
    """

    force_i: jnp.ndarray
    torque_i: jnp.ndarray
    torque_j: jnp.ndarray
    shear: jnp.ndarray
    roll: jnp.ndarray | None
    touching: jnp.ndarray


def contact_forces(delta, en, v_i, v_j, w_i, w_j, rad_i, rad_j, r_eff, m_eff, is_wall,
                   shear, roll, mat: Material, dt, *, rolling_model: str, limit_force: bool,
                   tangential_damping: bool) -> ContactOut:
    """Hertz normal + Mindlin tangential history + rolling friction for M contacts.

    Args (M = number of contacts; inactive ones have delta <= 0):
      delta: (M,) overlap [m].
      en: (M, 3) unit normal from j to i (x_i - x_j over |x_i - x_j|; for a wall,
        from the wall into the sphere).
      v_i, v_j: (M, 3) velocities [m/s]; for a wall v_j is the wall velocity.
      w_i, w_j: (M, 3) angular velocities [rad/s] (w_j = 0 for walls).
      rad_i, rad_j: (M,) radii [m] (rad_j unused for walls).
      r_eff, m_eff: (M,) R* [m] and m* [kg] (walls: R_i and m_i).
      is_wall: python bool, static: j is a primitive wall (no spin, wall CDT arm).
      shear: (M, 3) tangential history xi [m]; roll: (M, 3) EPSD2 history or None.
      mat: effective material constants; dt: time step [s].
      rolling_model: 'none' | 'cdt' | 'epsd2'; limit_force, tangential_damping: static.
    Returns:
      :class:`ContactOut`; histories are zero where the contact is open.
    """
    touch = delta > 0
    tf = touch.astype(delta.dtype)
    d_pos = jnp.where(touch, delta, 1.0)           # double-where keeps grad finite at delta = 0
    sqrtval = jnp.sqrt(r_eff * d_pos)
    s_n = 2.0 * mat.y_eff * sqrtval
    s_t = 8.0 * mat.g_eff * sqrtval
    k_n = (4.0 / 3.0) * mat.y_eff * sqrtval       # secant stiffness: k_n delta = Hertz force
    k_t = s_t
    gamma_n = -2.0 * SQRT_FIVE_SIXTHS * mat.beta * jnp.sqrt(s_n * m_eff)
    gamma_t = -2.0 * SQRT_FIVE_SIXTHS * mat.beta * jnp.sqrt(s_t * m_eff)
    if not tangential_damping:
        gamma_t = jnp.zeros_like(gamma_t)

    v_r = v_i - v_j
    v_n = _dot(v_r, en)                             # < 0 on approach (LIGGGHTS sign)
    f_elastic = k_n * d_pos
    f_n = f_elastic - gamma_n * v_n
    if limit_force:
        f_n = jnp.maximum(f_n, 0.0)
    f_n = f_n * tf

    # Relative tangential velocity at the contact point, contact arms R - delta/2.
    cr_i = rad_i - 0.5 * d_pos
    cr_j = rad_j - 0.5 * d_pos
    w_r = cr_i[:, None] * w_i + (0.0 if is_wall else cr_j[:, None] * w_j)
    v_t = v_r - v_n[:, None] * en
    v_tr = v_t + jnp.cross(en, w_r)

    # Mindlin spring with history: increment, project on the tangent plane, then cap.
    xi = shear + v_tr * dt
    xi = xi - _dot(xi, en)[:, None] * en
    xi = xi * tf[:, None]
    f_t = -k_t[:, None] * xi
    f_t_mag, _ = _safe_norm(f_t)
    f_fric = mat.mu * jnp.abs(f_n)
    sliding = f_t_mag > f_fric
    ratio = jnp.where(sliding, f_fric / jnp.where(sliding, f_t_mag, 1.0), 1.0)
    f_t_slide = f_t * ratio[:, None]
    xi = jnp.where(sliding[:, None], -f_t_slide / jnp.where(touch, k_t, 1.0)[:, None], xi)
    f_t = jnp.where(sliding[:, None], f_t_slide, f_t - gamma_t[:, None] * v_tr) * tf[:, None]

    force_i = f_n[:, None] * en + f_t
    tor = jnp.cross(en, f_t)
    torque_i = -cr_i[:, None] * tor
    torque_j = -cr_j[:, None] * tor

    new_roll = None
    if rolling_model != "none":
        w_roll = w_i if is_wall else w_i - w_j
        if rolling_model == "cdt":
            # Constant directional torque from the elastic normal force only.
            wmag, nz = _safe_norm(w_roll)
            arm = cr_i if is_wall else r_eff           # rolling_model_cdt.h: wall uses cri
            scale = mat.mu_r * f_elastic * arm * tf / jnp.where(nz, wmag, 1.0)
            r_tq = w_roll * jnp.where(nz, scale, 0.0)[:, None]
            r_tq = r_tq - _dot(r_tq, en)[:, None] * en   # no torsion
        else:  # epsd2: elastic-plastic spring, no dashpot, k_r = k_t R*^2
            if is_wall:  # LIGGGHTS feeds sidata.wr = cri/(R - delta) * omega_i for walls
                w_roll = w_roll * (cr_i / (rad_i - d_pos))[:, None]
            w_t = w_roll - _dot(w_roll, en)[:, None] * en
            k_r = k_t * r_eff**2
            r_tq = roll + w_t * (dt * k_r)[:, None]
            r_max = jnp.abs(f_n) * r_eff * mat.mu_r
            r_mag, _ = _safe_norm(r_tq)
            over = r_mag > r_max
            r_tq = r_tq * jnp.where(over, r_max / jnp.where(over, r_mag, 1.0), 1.0)[:, None]
            r_tq = r_tq * tf[:, None]
            new_roll = r_tq
        torque_i = torque_i - r_tq
        torque_j = torque_j + r_tq
    return ContactOut(force_i, torque_i, torque_j, xi, new_roll, touch)


def elastic_energy(delta, r_eff, y_eff):
    """Hertz elastic energy (8/15) Y* sqrt(R*) delta^(5/2) [J] of each contact (delta > 0)."""
    d = jnp.maximum(delta, 0.0)
    return (8.0 / 15.0) * y_eff * jnp.sqrt(r_eff) * d**2.5
