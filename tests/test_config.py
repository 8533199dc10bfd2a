"""Config loading and validation: errors name the key, the value and the limit."""
import math

import pytest

from vigs_jax import config
from vigs_jax.config import ConfigError


def test_paper_config_is_table_one():
    cfg = config.load("paper_vdgs")
    s, p = cfg.scene, cfg.params
    assert s.n_particles == 800 and s.radius == 0.005
    assert (s.cyl_radius, s.cyl_height, s.wall_height) == (0.075, 0.2, 0.02)
    assert float(p.youngs_modulus) == 5e7 and float(p.poisson_ratio) == pytest.approx(0.45)
    assert float(p.restitution) == pytest.approx(0.95) and float(p.friction) == 0.5
    assert float(p.rolling_friction) == pytest.approx(0.03) and float(p.density) == 2500
    assert float(p.amplitude) == pytest.approx(0.01) and float(p.frequency) == 50
    assert float(p.dt) == pytest.approx(1e-5) and list(p.gravity) == pytest.approx([0, -9.81, 0])
    assert s.rolling_model == "cdt" and cfg.run.snapshot_rate == 400
    assert cfg.steps_per_series() == 10 and cfg.series_per_snapshot() == 25


def test_demo_loads_and_is_reduced():
    cfg = config.load("demo")
    assert cfg.scene.n_particles < 800 and cfg.run.duration > 0


def test_collision_time_of_table_one():
    # physics.md: t_c ~ 0.4 ms at 3.14 m/s, so dt = 1e-5 s is ~t_c/40.
    tc, v = config.collision_time_limit(config.load("paper_vdgs").raw)
    assert v == pytest.approx(2 * math.pi * 50 * 0.01)
    assert 3.9e-4 < tc < 4.2e-4


@pytest.mark.parametrize("over, key, needle", [
    ({"material": {"restitution": 0.0}}, "material.restitution", "(0, 1]"),
    ({"material": {"restitution": 1.2}}, "material.restitution", "(0, 1]"),
    ({"material": {"poisson_ratio": 0.5}}, "material.poisson_ratio", "[0, 0.5)"),
    ({"material": {"poisson_ratio": -0.1}}, "material.poisson_ratio", "[0, 0.5)"),
    ({"material": {"friction": -0.1}}, "material.friction", ">= 0"),
    ({"material": {"rolling_friction": -1.0}}, "material.rolling_friction", ">= 0"),
    ({"scene": {"particles": {"diameter": -0.01}}}, "scene.particles.diameter", "> 0"),
    ({"scene": {"particles": {"count": 0}}}, "scene.particles.count", ">= 1"),
    ({"material": {"density": -1.0}}, "material.density", "> 0"),
    ({"time": {"dt": 5e-5}}, "time.dt", "t_c/10"),
    ({"scene": {"wall": {"height": 0.01}}}, "scene.wall.height", "bottom lid"),
])
def test_rejects_non_physical(over, key, needle):
    with pytest.raises(ConfigError) as e:
        config.from_dict(over)
    msg = str(e.value)
    assert key in msg and needle in msg


def test_dt_message_names_value_and_limit():
    with pytest.raises(ConfigError) as e:
        config.from_dict({"time": {"dt": 5e-5}})
    msg = str(e.value)
    assert "5e-05" in msg and "4.0" in msg  # the limit t_c/10 = 4.05e-5 s


def test_unknown_key_and_wrong_type():
    with pytest.raises(ConfigError, match="unknown key 'material.frictoin'"):
        config.from_dict({"material": {"frictoin": 0.3}})
    with pytest.raises(ConfigError, match="'scene.particles.count' must be an integer"):
        config.from_dict({"scene": {"particles": {"count": 80.5}}})
    with pytest.raises(ConfigError, match="'material.friction' must be a number"):
        config.from_dict({"material": {"friction": "high"}})
    with pytest.raises(ConfigError, match="rolling_model"):
        config.from_dict({"scene": {"rolling_model": "magic"}})


def test_output_rates_must_divide():
    with pytest.raises(ConfigError, match="series_interval"):
        config.from_dict({"output": {"series_interval": 1.5e-5}})


def test_zero_rolling_friction_removes_the_term_statically():
    assert config.from_dict({"material": {"rolling_friction": 0.0}}).scene.rolling_model == "none"


def test_presets_set_dt_from_the_collision_time_and_the_numerics():
    from vigs_jax.config import collision_time_limit, presets

    assert presets() == ["accurate", "balanced", "fast", "paper"]
    for name, n, cpd, ci in (("fast", 10, 3, 5), ("balanced", 20, 5, 8), ("paper", 40, 8, 15), ("accurate", 40, 8, 5)):
        cfg = config.load("paper_vigs", preset=name)
        tc, _ = collision_time_limit(cfg.raw)
        dt = float(cfg.raw["time"]["dt"])
        series = cfg.run.series_interval          # the largest dt <= t_c/n that divides the series interval
        assert dt <= tc / n and dt == pytest.approx(series / math.ceil(series / (tc / n)), rel=1e-12)
        assert cfg.steps_per_series() * dt == pytest.approx(cfg.run.series_interval)
        assert cfg.raw["fluid"]["cells_per_diameter"] == cpd and cfg.scene.fluid.coupling_interval == ci
    # the paper preset on the paper scene is Table I itself
    assert config.load("paper_vigs", preset="paper").raw == config.load("paper_vigs").raw
    # a dry scene takes a preset without gaining a fluid
    assert config.load("demo", preset="fast").scene.fluid is None
    with pytest.raises(ConfigError, match="preset 'ultra' not found"):
        config.load("demo", preset="ultra")
