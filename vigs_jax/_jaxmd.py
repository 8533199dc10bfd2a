"""jax-md's list code without jax-md's package import.

``import jax_md`` runs its ``__init__``, which imports every jax-md module: the
energies, the neural-network potentials (e3nn-jax, flax, haiku) and more. We use
three small modules (``partition``, ``space``, ``dataclasses``); importing the
package cost 4-6 s of every ``vigs`` process on this CPU, more than half of a warm
short run's fixed cost (measured with ``python -X importtime``).

:func:`register` puts a package object for ``jax_md`` in ``sys.modules`` with the
real package's search path but without running its ``__init__``: ``from jax_md
import partition`` then imports only what it needs. Any other jax-md module is
imported on first use (``jax_md.energy`` or ``from jax_md import energy`` both work),
so a user's own jax-md code is not broken by importing vigs_jax first. If jax-md
was imported already, nothing is done.
"""
from __future__ import annotations

import importlib
import importlib.util
import sys
import types


class _LazyPackage(types.ModuleType):
    """A package whose submodules are imported on attribute access."""

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        try:
            return importlib.import_module(f"{self.__name__}.{name}")
        except ModuleNotFoundError as e:
            raise AttributeError(f"module {self.__name__!r} has no attribute {name!r}") from e


def register() -> None:
    """Make ``jax_md`` importable without its ``__init__`` (see the module docstring).
    A no-op if jax-md is imported already or not installed (the real import then
    raises where it is used)."""
    if "jax_md" in sys.modules:
        return
    spec = importlib.util.find_spec("jax_md")
    if spec is None or not spec.submodule_search_locations:
        return
    pkg = _LazyPackage("jax_md", "jax-md's modules, imported on first use (vigs_jax._jaxmd)")
    pkg.__path__ = list(spec.submodule_search_locations)
    pkg.__spec__ = spec
    pkg.__file__ = spec.origin
    pkg.__package__ = "jax_md"
    pkg.__loader__ = spec.loader
    sys.modules["jax_md"] = pkg
