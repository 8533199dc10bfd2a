"""Sensitivities d(observable)/d(parameter) through a DEM or coupled DEM-fluid run.

The observable is a time average over ``n_steps`` steps of a per-step quantity
(:data:`OBSERVABLES`): E_TK, the bed's centre-of-mass height, or the mean
hydrodynamic force on the spheres (immersed scenes). Any field of
:class:`~vigs_jax.config.Params` can be differentiated: amplitude, frequency,
restitution, friction, fluid_density, viscosity, ...

Memory is bounded by checkpointing: the run is a ``lax.scan`` over chunks of
``checkpoint_every`` steps, each chunk wrapped in ``jax.checkpoint``, so reverse
mode stores one state per chunk and re-runs one chunk at a time on the way back:
memory ~ (n_steps / k + k) states instead of n_steps (k ~ sqrt(n_steps) is the
optimum; measured in BENCHMARKS.md). Forward mode (``jax.jvp``) needs no storage
and costs one tangent per parameter.

The dynamics are chaotic: the gradient of a finite-horizon average grows
exponentially with the horizon and its spread over nearby initial packings
grows with it (docs/sensitivity.md measures both). For long-time averages use
:func:`ensemble_sensitivity`: the mean of short-horizon gradients started from
many states along the attractor (Lea, Allen & Haine 2000), with its standard
error.

The contact law has kinks (contact onset, Coulomb sliding): a gradient is the
derivative of the trajectory's smooth branch, which matches finite differences
only with steps small enough to cross no onset (tests use 1e-7 relative).
"""
from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


def _etk(model, s, p):
    return model.kinetic_energy(s, p)


def _com_height(model, s, p):
    return jnp.mean(model.particles(s).pos[:, 1])


def _hydro_force(model, s, p):
    if model.scene.fluid is None:
        raise ValueError("observable 'hydro_force' needs an immersed scene (fluid.enabled: true)")
    return jnp.mean(s.fluid.force[:, 1])


OBSERVABLES: dict[str, Callable] = {
    "etk": _etk,                  # E_TK = sum 1/2 m |v|^2 [J]
    "com_height": _com_height,    # mean sphere height y [m]
    "hydro_force": _hydro_force,  # mean vertical hydrodynamic (stress) force per sphere [N]
}


class Sensitivity(NamedTuple):
    """value: the time-averaged observable; grad: {param name: d value / d param};
    error: the run's error bits (0 = clean; see vigs_jax.errors.Error)."""

    value: float
    grad: dict
    error: int


def time_average(dem, observable: str | Callable, n_steps: int, checkpoint_every: int | None = None):
    """``f(state, params) -> (mean over the n_steps steps of the observable, final state)``.

    Pure, jit/grad/jvp/vmap-able. Each chunk of ``checkpoint_every`` steps
    (default ~sqrt(n_steps), must divide ``n_steps``) is a ``jax.checkpoint``.
    """
    obs = OBSERVABLES[observable] if isinstance(observable, str) else observable
    k = checkpoint_every or _default_chunk(n_steps)
    if k < 1 or n_steps % k:
        raise ValueError(f"checkpoint_every = {k} must be >= 1 and divide n_steps = {n_steps}")

    def run(state, params):
        @jax.checkpoint
        def chunk(carry, _):
            def body(_, c):
                s, acc = c
                s = dem.step(s, params)
                return s, acc + obs(dem, s, params)
            return jax.lax.fori_loop(0, k, body, carry), None

        zero = jnp.zeros((), dem.particles(state).pos.dtype)
        (final, acc), _ = jax.lax.scan(chunk, (state, zero), None, length=n_steps // k)
        return acc / n_steps, final

    return run


def _default_chunk(n: int) -> int:
    k = max(1, int(round(np.sqrt(n))))
    while n % k:
        k -= 1
    return k


def _value(theta, state, params, model, observable, n_steps: int, k: int):
    out, final = time_average(model, observable, n_steps, k)(state, params.replace(**theta))
    return out, model.error(final)


@functools.partial(jax.jit, static_argnums=(3, 4, 5, 6))
def _reverse(theta, state, params, model, observable, n_steps, k):
    return jax.value_and_grad(_value, has_aux=True)(theta, state, params, model, observable, n_steps, k)


@functools.partial(jax.jit, static_argnums=(3, 4, 5, 6, 7))
def _forward(theta, state, params, model, observable, n_steps, k, wrt):
    value = lambda t: _value(t, state, params, model, observable, n_steps, k)  # noqa: E731
    out, err = value(theta)
    grads = {}
    for name in wrt:  # one tangent per parameter
        tangent = {n: jnp.zeros_like(v) if n != name else jnp.ones_like(v) for n, v in theta.items()}
        _, dv = jax.jvp(lambda t: value(t)[0], (theta,), (tangent,))
        grads[name] = dv
    return (out, err), grads


_value_jit = jax.jit(_value, static_argnums=(3, 4, 5, 6))


def _compiled(dem, observable, n_steps: int, k: int, wrt: tuple, mode: str):
    """``f(theta, state, params)`` for a mode; compiled and cached by ``jax.jit`` (the model,
    the observable and the sizes are static arguments; models hash by their scene)."""
    if mode == "reverse":
        return lambda th, s, p: _reverse(th, s, p, dem, observable, n_steps, k)
    if mode == "forward":
        return lambda th, s, p: _forward(th, s, p, dem, observable, n_steps, k, tuple(wrt))
    if mode == "value":
        return lambda th, s, p: _value_jit(th, s, p, dem, observable, n_steps, k)
    raise ValueError(f"mode = {mode!r} must be 'reverse', 'forward' or 'value'")


def _fields(wrt, params) -> list[str]:
    from .config import param_field

    fields = [param_field(n) for n in wrt]
    bad = [n for n, f in zip(wrt, fields) if f not in params._fields]
    if bad:
        raise ValueError(f"wrt names {bad} are not traced parameters")
    return fields


def sensitivity(dem, state, params, wrt=("vibration.amplitude",), observable: str = "etk", n_steps: int = 1000,
                checkpoint_every: int | None = None, mode: str = "reverse", max_reallocations: int = 4) -> Sensitivity:
    """d(time-averaged observable)/d(params[wrt]) over ``n_steps`` steps from ``state``.

    Args:
      dem, state, params: a model (``vigs_jax.build``), its state and
        :class:`~vigs_jax.config.Params` (jax arrays).
      wrt: dotted config keys of traced parameters (``vibration.amplitude``,
        ``material.restitution``, ``fluid.viscosity``, ...; ``config.PARAM_KEYS``).
        Bare Params field names are accepted too. The grad dict is keyed as given.
      observable: a key of :data:`OBSERVABLES` (or a callable (model, s, p) -> scalar).
      n_steps: horizon in DEM steps; checkpoint_every: chunk length (divides n_steps).
      mode: 'reverse' (one backward pass for all parameters) or 'forward' (one
        jvp per parameter, no stored trajectory).
    Returns:
      :class:`Sensitivity`. A buffer overflow re-allocates the buffers and repeats
      the computation (runner.replaying); any other error bit is returned, not hidden.
    """
    from .runner import replaying

    fields = _fields(wrt, params)
    if isinstance(observable, str) and observable not in OBSERVABLES:
        raise ValueError(f"observable = {observable!r} is not one of {sorted(OBSERVABLES)}")
    if observable == "hydro_force" and dem.scene.fluid is None:
        raise ValueError("observable 'hydro_force' needs an immersed scene (fluid.enabled: true)")
    k = checkpoint_every or _default_chunk(n_steps)
    if k < 1 or n_steps % k:
        raise ValueError(f"checkpoint_every = {k} must be >= 1 and divide n_steps = {n_steps}")
    theta = {f: jnp.asarray(getattr(params, f)) for f in fields}
    fn = _compiled(dem, observable, n_steps, k, tuple(fields), mode)
    ((val, err), grads), _, _, _ = replaying(
        lambda s, p: fn(theta, s, p), state, params, error_of=lambda o: o[0][1], reallocate=dem.reallocate,
        max_replays=max_reallocations, what="sensitivity()")
    return Sensitivity(float(val), {n: float(grads[f]) for n, f in zip(wrt, fields)}, int(err))


def ensemble_sensitivity(dem, states, params, wrt=("vibration.amplitude",), observable: str = "etk",
                         n_steps: int = 1000, checkpoint_every: int | None = None) -> dict:
    """Ensemble estimator of d<observable>/d(param) for long-time averages.

    ``states``: a batch (leading axis M, e.g. ``model.stack`` of snapshots
    of one trajectory spaced by more than the decorrelation time) of starting
    states on the attractor (``model.stack`` of states; ``wrt``: dotted keys as in
    :func:`sensitivity`). Each member's reverse-mode gradient over the short
    horizon ``n_steps`` is computed (vmapped); returns {'mean': {name: ...},
    'stderr': {...}, 'samples': {name: (M,)}, 'value': mean observable,
    'errors': (M,) error bits}.
    """
    fields = _fields(wrt, params)
    k = checkpoint_every or _default_chunk(n_steps)
    theta = {f: jnp.asarray(getattr(params, f)) for f in fields}
    fn = _ensemble_fn(dem, observable, n_steps, k)
    (vals, errs), grads = fn(theta, states, params)
    m = vals.shape[0]
    samples = {n: np.asarray(grads[f]) for n, f in zip(wrt, fields)}
    return {"mean": {n: float(samples[n].mean()) for n in wrt},
            "stderr": {n: float(samples[n].std(ddof=1) / np.sqrt(m)) if m > 1 else float("nan") for n in wrt},
            "samples": samples, "value": float(np.mean(vals)), "errors": np.asarray(errs)}


@functools.partial(jax.jit, static_argnums=(3, 4, 5, 6))
def _ensemble(theta, states, params, model, observable, n_steps, k):
    g = jax.value_and_grad(lambda th, s, p: _value(th, s, p, model, observable, n_steps, k), has_aux=True)
    return jax.vmap(g, in_axes=(None, 0, None))(theta, states, params)


def _ensemble_fn(dem, observable, n_steps: int, k: int):
    return lambda th, s, p: _ensemble(th, s, p, dem, observable, n_steps, k)
