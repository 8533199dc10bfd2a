"""Contact law against analytic results (float64).

Conventions: restitution is the ratio of separation to approach normal speed
after the spheres separate, with LIGGGHTS' default (no clipping of attractive
normal force, limit_force off); with limit_force on LIGGGHTS' documented higher
values (0.5 -> 0.55) are reproduced.
"""
import math

import numpy as np
import pytest

from helpers import setup, tiny_config, trajectory

R = 0.005
NO_G = [0.0, 0.0, 0.0]


def hertz_theory(m_eff, r_eff, y_eff, v):
    tc = 2.868 * (m_eff**2 / (r_eff * y_eff**2 * v)) ** 0.2
    dmax = (15 * m_eff * v**2 / (16 * y_eff * math.sqrt(r_eff))) ** 0.4
    return tc, dmax


def _impact(kind, e, v0=1.0, limit_force=False, n=500, every=2):
    c = tiny_config(material={"restitution": e, "friction": 0.0}, gravity=NO_G,
                    scene={"limit_force": limit_force, "particles": {"count": 2 if kind == "pp" else 1}})
    if kind == "pp":
        pos, vel = [[-R - 1e-6, 0.05, 0], [R + 1e-6, 0.05, 0]], [[v0, 0, 0], [-v0, 0, 0]]
    else:
        pos, vel = [[0.0, R + 1e-6, 0.0]], [[0.0, -v0, 0.0]]
    cfg, dem, p, s = setup(c, pos, vel=vel)
    _, obs = trajectory(dem, s, p, n, every)
    x = np.asarray(obs["pos"])
    gap = (x[:, 1, 0] - x[:, 0, 0] - 2 * R) if kind == "pp" else (x[:, 0, 1] - R)
    v = np.asarray(obs["vel"])
    v_out = (v[-1, 1, 0] - v[-1, 0, 0]) / (2 * v0) if kind == "pp" else v[-1, 0, 1] / v0
    return cfg, gap, v_out, float(p.dt) * every


@pytest.mark.parametrize("kind", ["pp", "pw"])
def test_hertz_duration_and_overlap(kind):
    cfg, gap, v_out, dt_rec = _impact(kind, 1.0)
    m = 2500 * 4 / 3 * math.pi * R**3
    y_eff = 5e7 / (2 * (1 - 0.45**2))
    if kind == "pp":
        tc, dmax = hertz_theory(m / 2, R / 2, y_eff, 2.0)
    else:
        tc, dmax = hertz_theory(m, R, y_eff, 1.0)
    duration = np.sum(gap < 0) * dt_rec
    assert duration == pytest.approx(tc, rel=0.02)
    assert -gap.min() == pytest.approx(dmax, rel=0.02)
    assert v_out == pytest.approx(1.0, abs=1e-4)  # elastic


@pytest.mark.parametrize("e", [0.3, 0.5, 0.95])
@pytest.mark.parametrize("kind", ["pp", "pw"])
def test_restitution_reproduced(kind, e):
    _, _, v_out, _ = _impact(kind, e)
    assert v_out == pytest.approx(e, rel=0.005)


def test_restitution_with_limit_force_matches_liggghts_note():
    # physics.md: with clipping the effective restitution is higher (0.5 -> 0.55).
    _, _, v_out, _ = _impact("pw", 0.5, limit_force=True)
    assert v_out == pytest.approx(0.55, abs=0.005)


def _on_floor(v0, w0, mu, mu_r, n, every, dt=1e-5, rolling_model="cdt"):
    c = tiny_config(material={"friction": mu, "rolling_friction": mu_r, "restitution": 0.5},
                    time={"dt": dt}, scene={"container": {"radius": 0.3}, "rolling_model": rolling_model})
    m = 2500 * 4 / 3 * math.pi * R**3
    y_eff = 5e7 / (2 * (1 - 0.45**2))
    d_eq = (m * 9.81 / (4 / 3 * y_eff * math.sqrt(R))) ** (2 / 3)
    cfg, dem, p, s = setup(c, [[0.0, R - d_eq, 0.0]], vel=[[v0, 0, 0]], omega=[[0, 0, w0]])
    _, obs = trajectory(dem, s, p, n, every)
    t = (np.arange(n) + 1) * every * dt
    return t, np.asarray(obs["vel"])[:, 0, 0], np.asarray(obs["omega"])[:, 0, 2]


def test_sliding_sphere_starts_rolling():
    v0, mu, g = 1.0, 0.5, 9.81
    t, vx, wz = _on_floor(v0, 0.0, mu, 0.0, 800, 10)
    slip = vx + R * wz                      # contact-point velocity
    t_roll = t[np.argmax(slip < 1e-3 * v0)]
    assert t_roll == pytest.approx(2 * v0 / (7 * mu * g), rel=0.02)
    assert vx[-1] == pytest.approx(5 * v0 / 7, rel=0.02)
    # while sliding the sphere decelerates at mu g
    k = t < 0.5 * t_roll
    assert -np.polyfit(t[k], vx[k], 1)[0] == pytest.approx(mu * g, rel=0.02)


@pytest.mark.parametrize("model", ["cdt", "epsd2"])
def test_rolling_friction_deceleration(model):
    # CDT: constant torque mu_r F_n R; EPSD2: its spring saturates at the same cap.
    v0, mu_r, g = 0.5, 0.03, 9.81
    t, vx, _ = _on_floor(v0, -v0 / R, 0.5, mu_r, 500, 20, rolling_model=model)
    k = t > 0.01
    decel = -np.polyfit(t[k], vx[k], 1)[0]
    assert decel == pytest.approx(5 / 7 * mu_r * g, rel=0.02)


# Chung & Ooi (2011), test 4: alumina sphere on a rigid plane, constant normal
# speed 3.9 m/s, incident tangential speed varied.
C_O = {"E": 3.8e11, "nu": 0.23, "rho": 4000.0, "R": 2.55e-3, "mu": 0.092, "e": 0.98, "vn": 3.9}


def _oblique(tan_theta):
    r = C_O["R"]
    c = tiny_config(
        scene={"particles": {"count": 1, "diameter": 2 * r}, "rolling_model": "none"},
        material={"youngs_modulus": C_O["E"], "poisson_ratio": C_O["nu"], "density": C_O["rho"],
                  "restitution": C_O["e"], "friction": C_O["mu"], "rolling_friction": 0.0},
        gravity=NO_G, time={"dt": 2e-8})
    vn, vt = C_O["vn"], C_O["vn"] * tan_theta
    cfg, dem, p, s = setup(c, [[0.0, r + 1e-7, 0.0]], vel=[[vt, -vn, 0.0]])
    _, obs = trajectory(dem, s, p, 60, 10)
    v = np.asarray(obs["vel"])[-1, 0]
    w = np.asarray(obs["omega"])[-1, 0]
    return v, w


def test_oblique_impact_sliding_to_sticking():
    """Gross sliding above tan(theta_c) = 3.5 mu (1+e), sticking with reversal below.

    Rigid-body theory: above the limit the tangential impulse is mu times the
    normal one and the contact point's tangential restitution is
    e_t = -(1 - tan_c / tan); below, e_t = 0. Mindlin compliance adds the known
    signature of the test (Maw, Barber & Fawcett 1976): at intermediate angles the
    contact point's tangential velocity reverses (e_t > 0), and the impulse ratio
    falls below mu.
    """
    mu, e, vn, r = C_O["mu"], C_O["e"], C_O["vn"], C_O["R"]
    tan_c = 3.5 * mu * (1 + e)

    def measure(f):
        v, w = _oblique(f * tan_c)
        vt0 = f * tan_c * vn
        assert v[1] / vn == pytest.approx(e, rel=0.005)
        return (vt0 - v[0]) / ((1 + e) * vn * mu), -(v[0] + w[2] * r) / vt0, -w[2] * r / ((1 + e) * vn)

    for f in (1.1, 1.5, 3.0, 6.0):          # gross sliding
        ratio, et, spin = measure(f)
        assert ratio == pytest.approx(1.0, rel=0.01)
        assert et == pytest.approx(-(1 - 1 / f), abs=0.01)
        assert spin == pytest.approx(2.5 * mu, rel=0.01)
    sticking = [measure(f) for f in (0.3, 0.5, 0.7)]
    assert all(ratio < 0.95 for ratio, _, _ in sticking)
    assert all(et > 0.1 for _, et, _ in sticking)   # reversal of the contact point
    ratios = [x[0] for x in sticking]
    assert ratios == sorted(ratios)                  # impulse grows with the angle
