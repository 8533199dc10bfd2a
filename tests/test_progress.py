"""vigs_jax.progress: the tqdm bar over simulated time (no jax)."""
import io
import time

import pytest

pytest.importorskip("tqdm")

from vigs_jax.progress import progress_bar  # noqa: E402


def _bar(total, **kw):
    b = progress_bar(total, **kw)
    if b._bar is not None:          # draw into a buffer, not the test's stderr
        b._bar.fp = io.StringIO()
    return b


def test_bar_shows_simulated_time_wall_and_eta():
    b = _bar(1.0, label="t")
    b.update(0.0)                  # the first call marks the start
    time.sleep(0.05)
    b.update(0.25, note="nlist 2x")
    time.sleep(0.05)
    b.update(0.5)
    line = str(b._bar)
    assert line.startswith("t:") and "0.5/1 s" in line and "50%" in line
    assert "wall 00:00" in line and "ETA 00:0" in line and "nlist 2x" in line
    assert b.t_sim == 0.5 and b.wall_seconds >= 0.1
    b.update(0.4)                  # a replayed chunk: the bar does not go back
    assert b._bar.n == 0.5
    b.update(2.0)                  # clipped to the total
    assert b._bar.n == 1.0 and "100%" in str(b._bar)
    b.close()
    b.close()                      # idempotent
    assert b._bar is None


def test_restart_leaves_the_time_done_out_of_the_rate():
    b = _bar(2.0, label="t")
    b.update(1.5)                  # a restart from t0 = 1.5 s
    assert b._bar.initial == 1.5 and b._bar.n == 1.5
    time.sleep(0.05)
    b.update(1.6)
    rate = b._bar.format_dict["rate"] or (0.1 / b._bar.format_dict["elapsed"])
    assert rate < 0.1 / 0.04       # 0.1 sim-s in >= 0.05 wall-s, not 1.6 sim-s
    b.close()


def test_disabled_and_empty_bars_draw_nothing(capsys):
    for b in (progress_bar(1.0, enabled=False), progress_bar(0.0)):
        assert not b.enabled and b._bar is None
        b.update(0.5, note="x")
        b.close()
    with progress_bar(1.0, enabled=False, label="settle", unit="s") as b:
        b.update(1.0)
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""
