"""The natural-convection file (vigs_jax.natconv): convergence history and final fields.

Layout (units from :mod:`vigs_jax.outputs.schema` NATCONV_*)::

    /vigs_jax              attrs: format "vigs_jax-natconv", version, created, config (YAML),
                           status, the case numbers (Ra, Pr, dT, ...) and, at close, the summary
    /vigs_jax/grid         attrs: shape, dx [m], origin [m]
    /observables/<q>/{value (K,), step (K,), time (K,) [s]}   one row per convergence check:
                           residual_T, residual_u, heat_bottom, heat_top, u_max, dt
    /fields/<q>/value      the latest fields, replaced at each check (attr time [s]; /fields
                           attr checks: the history rows they belong to):
                           temperature (nx, ny, nz) K, velocity (nx, ny, nz, 3) m/s at cell
                           centres, pressure (nx, ny, nz) m^2/s^2
"""
from __future__ import annotations

import numpy as np

from . import h5
from .live import LiveFile, guarded_write
from .schema import NATCONV_FIELDS, NATCONV_FORMAT, NATCONV_HISTORY, VERSION


class NatconvWriter(LiveFile):
    """/observables appended and /fields replaced per convergence check, each check one
    unit of :mod:`.live` (space reserved, one writer, rollback, readable while written).

    The new fields are written beside the old ones (``/fields_new``) and moved in, so a
    failure part-way leaves the last complete check's fields and history."""

    unit = "convergence check"

    def __init__(self, path, cfg, grid, nums):
        self.t_top = cfg.temperature.top
        self.cols = tuple(NATCONV_HISTORY)          # row order of check(): time first
        self.k, self.t = 0, None                    # checks written, time of the last [s]
        self._open(path, "w", lambda: self._create(cfg, grid, nums))

    def _create(self, cfg, grid, nums):
        import yaml

        from ..config import to_dict

        m = h5.write_root(self.f, NATCONV_FORMAT, VERSION, yaml.safe_dump(to_dict(cfg), sort_keys=False),
                          status="running")
        g = m.create_group("grid")
        g.attrs.update(shape=grid.shape, dx=grid.dx, origin=grid.origin)
        for k, v in nums.items():
            m.attrs[k] = v
        o = self.f.create_group("observables")
        clock = h5.element(o, "residual_T", (), "f8", NATCONV_HISTORY["residual_T"][0],
                           NATCONV_HISTORY["residual_T"][1], chunk_t=64)
        for name in self.cols[2:]:
            unit, desc = NATCONV_HISTORY[name]
            h5.element(o, name, (), "f8", unit, desc, chunk_t=64, clock=clock)

    def check(self, row, flow, grid):
        """row: values in NATCONV_HISTORY order (time [s] first); flow: the natconv state."""
        from ..fluid.grid import to_centers

        fields = {"temperature": np.asarray(flow.T) + self.t_top,
                  "velocity": np.asarray(to_centers(flow.u, grid)), "pressure": np.asarray(flow.p)}
        guarded_write(self, lambda: self._check(row, fields), sum(a.nbytes for a in fields.values()) + 1024)
        self.k, self.t = self.k + 1, float(row[0])

    def _check(self, row, fields):
        o = self.f["observables"]
        h5.append(o["residual_T/time"], [row[0]])
        h5.append(o["residual_T/step"], [self.k])    # the check number
        for name, v in zip(self.cols[1:], row[1:]):
            h5.append(o[f"{name}/value"], [v])
        if "fields_new" in self.f:
            del self.f["fields_new"]
        grp = self.f.create_group("fields_new")
        grp.attrs["checks"] = self.k + 1
        for name, a in fields.items():
            ds = grp.create_dataset(f"{name}/value", data=a)
            ds.attrs["unit"], ds.attrs["description"] = NATCONV_FIELDS[name]
            grp[name].attrs["time"] = float(row[0])
        if "fields" in self.f:
            del self.f["fields"]
        self.f.move("fields_new", "fields")

    def held(self) -> str | None:
        return None if not self.k else f"every convergence check up to t = {self.t:.6g} s ({self.k} check{'s' * (self.k != 1)})"

    def rollback(self) -> str | None:
        """Keep (or finish moving in) complete fields and the history rows up to them."""
        try:
            f = self.f
            if "fields_new" in f:
                if "fields" in f:
                    del f["fields_new"]
                else:
                    f.move("fields_new", "fields")
            k = int(f["fields"].attrs["checks"]) if "fields" in f else 0
            h5.resize_all(f["observables"], k)
            f.flush()
            if k != self.k:
                self.k, self.t = k, float(f["observables/residual_T/time"][k - 1]) if k else None
            return self.held() or "no convergence check"
        except Exception:
            return None

    def finish(self, summary: dict, failed: bool = False) -> None:
        """The summary as /vigs_jax attributes, then close. ``failed``: another error is on
        its way (nothing raised here; a file without a check is removed: no stub)."""
        if failed and not self.k:
            self.close(quiet=True)
            self._remove()
            return

        def write():
            for k, v in summary.items():
                if isinstance(v, (int, float, str, bool)):
                    self.f["vigs_jax"].attrs[k] = v
        try:
            guarded_write(self, write, 4096)
        except Exception:
            if not failed:
                self.close(quiet=True)
                raise
        self.close(quiet=failed)


def read_natconv(path) -> dict:
    """A natural-convection file back as the dict natconv.plane_fields and natconv.convection take."""
    from ..config import parse_yaml
    from ..config.natconv import from_dict
    from ..fluid.grid import Grid
    from ..fluid.ib import cylinder_wall_fraction

    with h5.open_checked(path, NATCONV_FORMAT, VERSION, "vigs_jax natural-convection file") as f:
        h5.require(f, ["vigs_jax/grid", "observables/residual_T", "fields/temperature/value",
                       "fields/velocity/value"], "natural-convection file (no convergence check written)")
        m = f["vigs_jax"]
        cfg = from_dict(parse_yaml(m.attrs["config"], f"{path}: stored config"))
        g = m["grid"].attrs
        grid = Grid(tuple(int(x) for x in g["shape"]), float(g["dx"]), origin=tuple(float(x) for x in g["origin"]))
        res = {k: (v.item() if hasattr(v, "item") else v) for k, v in m.attrs.items() if k != "config"}
        o = f["observables"]
        hist = {"time": o["residual_T/time"][()]}
        hist.update({k: o[f"{k}/value"][()] for k in NATCONV_HISTORY if k != "time"})
        res.update(cfg=cfg, grid=grid, velocity_centres=f["fields/velocity/value"][()],
                   temperature=f["fields/temperature/value"][()], history=hist)
    res["solid"] = cylinder_wall_fraction(grid, cfg.container.radius, axis=1)
    return res
