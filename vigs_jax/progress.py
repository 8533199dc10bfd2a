"""Progress bars of the long loops (runs, sweeps, settling, natural convection), through tqdm.

``tqdm.auto`` draws a widget in Jupyter/Colab and a one-line bar on stderr in a
terminal. The bar counts **simulated time** (or any other float the loop advances,
e.g. a pseudo-time), and shows the wall time and the ETA that tqdm estimates from
the simulated-time rate::

    bar = progress_bar(cfg.run.duration, label="t")
    for ...:                       # after each compiled chunk
        bar.update(t_sim, note="nlist 2x")
    bar.close()

``update`` takes the *absolute* simulated time (as :class:`vigs_jax.run.Progress`
did), not an increment, so a driver that replays a chunk after an overflow can call
it again with the same or an earlier time. The first ``update`` only sets the start
(a restart from t0 > 0, or a first chunk that includes the compile), so that the
rate and the ETA measure the steady state.
"""
from __future__ import annotations

import time


class ProgressBar:
    """A tqdm bar over simulated time ``[0, total]``; see :func:`progress_bar`."""

    def __init__(self, total: float, label: str = "t", enabled: bool = True, unit: str = "s"):
        self.total, self.label, self.unit = float(total), label, unit
        self.enabled = bool(enabled) and self.total > 0
        self.t_sim = 0.0
        self.start_sim: float | None = None
        self.t0 = time.perf_counter()
        self._bar = None
        if self.enabled:
            from tqdm.auto import tqdm

            # total and n are simulated seconds; tqdm's rate is then sim-s per wall-s and its
            # ETA the remaining simulated time at the current rate
            self._bar = tqdm(total=self.total, desc=label, unit=unit, unit_scale=False, dynamic_ncols=True,
                             leave=True, bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.4g}/{total:.4g} "
                                                    + unit + " [wall {elapsed}, ETA {remaining}{postfix}]")

    def update(self, t_sim: float, note: str = "") -> None:
        """Advance the bar to simulated time ``t_sim`` (absolute, clipped to [0, total])."""
        t_sim = min(max(float(t_sim), 0.0), self.total) if self.total > 0 else float(t_sim)
        self.t_sim = t_sim
        if not self.enabled:
            return
        bar = self._bar
        if note:
            bar.set_postfix_str(note, refresh=False)
        if self.start_sim is None:
            # the first call marks the start (after the compile, or a restart's t0): tqdm's clock
            # restarts there and ``initial`` keeps the time already done out of the rate and ETA
            self.start_sim, self.t0 = t_sim, time.perf_counter()
            bar.initial = bar.n = bar.last_print_n = t_sim
            bar.start_t = bar.last_print_t = time.time()
            bar.refresh()
        elif t_sim > bar.n:
            bar.update(t_sim - bar.n)   # tqdm's smoothed rate (sim-s per wall-s) gives the ETA
            bar.refresh()
        else:                            # a replayed chunk: same or earlier time, new note
            bar.refresh()

    @property
    def wall_seconds(self) -> float:
        """Wall time since the first :meth:`update` (or since the bar was made)."""
        return time.perf_counter() - self.t0

    def close(self) -> None:
        """End the bar (idempotent)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def progress_bar(total: float, label: str = "t", enabled: bool = True, unit: str = "s") -> ProgressBar:
    """A progress bar over ``total`` simulated ``unit`` (tqdm.auto: a widget in notebooks).

    Args:
      total: the simulated time (or pseudo-time, or count) the loop will reach.
      label: the bar's description (``"t"``, ``"settle"``, ``"sweep 2/4"``).
      enabled: ``False`` (or ``total <= 0``) gives a bar that draws nothing.
      unit: the unit shown after the counts.
    Returns:
      an object with ``update(t_sim, note="")`` (absolute time) and ``close()``;
      also a context manager.
    """
    return ProgressBar(total, label=label, enabled=enabled, unit=unit)
