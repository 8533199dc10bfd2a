"""Models behind one protocol (protocol.py): a dry DEM, or a DEM composed with a fluid."""
from __future__ import annotations

from .protocol import Model


def build(scene) -> Model:
    """The model of ``scene``: the dry DEM, composed with the resolved fluid when the
    scene has a fluid section."""
    from ..dem.model import build as build_dem

    dem = build_dem(scene)
    if scene.fluid is None:
        return dem
    from .coupled import build as build_coupled

    return build_coupled(scene, dem)


__all__ = ["Model", "build"]
