"""The functions of the flat public API (re-exported by ``vigs_jax``).

Each name here is a thin, documented entry point over the module that owns
the work, so that a notebook never needs a private import.
"""
from __future__ import annotations


def build(scene):
    """The model of a scene: pure, jittable functions behind the model protocol.

    Args:
      scene: a :class:`~vigs_jax.config.Scene` or a whole :class:`~vigs_jax.config.Config`.
    Returns:
      a dry DEM model, or the DEM coupled to the resolved fluid when the scene has
      a ``fluid`` section (see docs/architecture.md).
    Raises:
      ValueError: a float64 scene while jax runs with x64 off (its arrays would
        silently be float32; call :func:`vigs_jax.set_precision` first).
    """
    import jax

    scene = getattr(scene, "scene", scene)
    if scene.dtype == "float64" and not jax.config.jax_enable_x64:
        raise ValueError("the scene's precision is float64 but jax has x64 off: call "
                         "vigs_jax.set_precision('float64') before any array is made")
    from .models import build as _build

    return _build(scene)


def simulate(cfg, out_path=None, **kw):
    """Settle (or take ``state=``) and vibrate a bed for ``cfg.run.duration``; see
    :func:`vigs_jax.run.simulate` for every option. Returns a ``RunResult``."""
    from .run import simulate as _simulate

    return _simulate(cfg, out_path, **kw)


def restart(path, duration=None, progress: bool = True):
    """Continue the run file ``path`` from its checkpoint up to ``duration`` [s]."""
    from .run import restart as _restart

    return _restart(path, duration=duration, progress=progress)


def load_sweep(source):
    """A sweep (base config x axes of dotted keys) from a YAML path, bundled name or dict."""
    from .sweep import load_sweep as _load

    return _load(source)


def run_sweep(sweep, out_path, progress: bool = True, mesh=None):
    """Run every case of a sweep as vmapped batches (sharded over local devices) -> HDF5 + CSV."""
    from .sweep import run_sweep as _run

    return _run(sweep, out_path, progress=progress, mesh=mesh)


# dotted config keys of the traced parameters -> the Params fields that hold them
def sensitivity(model, state, params, wrt=("vibration.amplitude",), observable: str = "etk", n_steps: int = 1000,
                **kw):
    """d(time-averaged observable)/d(parameters) over ``n_steps`` steps from ``state``.

    ``wrt``: dotted config keys (``vibration.amplitude``, ``material.restitution``,
    ``fluid.viscosity``, ...; a bare Params field name also works). The result's
    ``grad`` is keyed by the names as given.
    See :func:`vigs_jax.sensitivity.sensitivity` for the modes and checkpointing.
    """
    from .sensitivity import sensitivity as _sens

    return _sens(model, state, params, wrt=wrt, observable=observable, n_steps=n_steps, **kw)


def ensemble_sensitivity(model, states, params, wrt=("vibration.amplitude",), observable: str = "etk",
                         n_steps: int = 1000, **kw):
    """The mean and standard error of short-horizon sensitivities from a batch of states
    (``wrt`` as in :func:`sensitivity`; 'mean', 'stderr' and 'samples' keyed by those names)."""
    from .sensitivity import ensemble_sensitivity as _ens

    return _ens(model, states, params, wrt=wrt, observable=observable, n_steps=n_steps, **kw)


def time_average(model, observable, n_steps: int, checkpoint_every=None):
    """``f(state, params) -> (time average of observable over n_steps, final state)``: pure,
    jit/grad/vmap-able, checkpointed every ``checkpoint_every`` steps."""
    from .sensitivity import time_average as _ta

    return _ta(model, observable, n_steps, checkpoint_every)


def summarize_run(path, t_from=None) -> dict:
    """E_TK/(m a^2 f^2) per cycle, spectral peak and bed heights of a run file."""
    from .analysis.series import summarize_run as _sum

    return _sum(path, t_from)


def analyze_run(path, **kw) -> dict:
    """The paper's analyses (VWGI, PDFs, convection) of one run file; see vigs_jax.analysis.report."""
    from .analysis.report import analyze_run as _an

    return _an(path, **kw)
