"""Models: a DEM, or a DEM composed with a fluid, behind one protocol (protocol.py)."""
from __future__ import annotations


def build(scene):
    """The model of ``scene`` (dry DEM, or DEM + resolved fluid)."""
    from ..dem.model import build as _build

    return _build(scene)
