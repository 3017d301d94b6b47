# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The look shared by every figure of :mod:`lpv_core.plots`: sizes, colours, labels, insets."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.collections import LineCollection
from matplotlib.colors import BoundaryNorm, Colormap, ListedColormap, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .simulate import SimResult

DPI = 120
WIDTH = 9.0               # inches
PANEL_HEIGHT = 2.7        # inches per stacked panel
LEGEND_MAX_AGENTS = 5     # up to this many followers get legend entries, else a colorbar
LINES_MAX_FOLLOWERS = 50  # up to this many followers' curves are lines, else one collection
_CMAP = "viridis"
_CMAP_RANGE = (0.0, 0.88)  # avoid the pale yellow end of viridis
LEADER_STYLE = {"color": "black", "lw": 2.6, "zorder": 5}
FOLLOWER_LW = 1.1


def _new_figure(nrows: int, ncols: int = 1, height: float | None = None,
                sharex: bool | str = True, sharey: bool | str = False
                ) -> tuple[Figure, np.ndarray]:
    """A constrained-layout figure on an Agg canvas and its (nrows, ncols) axes array."""
    fig = Figure(figsize=(WIDTH, height or max(3.2, PANEL_HEIGHT * nrows + 0.9)), dpi=DPI,
                 layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=sharex, sharey=sharey, squeeze=False)
    return fig, axes


def _save(fig: Figure, path: Path) -> str:
    """Write ``fig`` as PNG to ``path`` and release it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.unlink(missing_ok=True)  # never written through a link (jsondata.write_text_atomic)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
    with os.fdopen(fd, "wb") as fh:
        fig.savefig(fh, dpi=DPI, format="png")
    os.replace(tmp, path)
    fig.clear()
    return str(path)


def _title(prefix: str, title: str) -> str:
    """``title`` prefixed by ``prefix`` (joined with ': ' unless the prefix ends in one)."""
    p = prefix.strip()
    if not p:
        return title
    return f"{p} {title}" if p[-1] in ":-|" else f"{p}: {title}"


def _follower_cmap(N: int) -> Colormap:
    """A discrete colormap with one colour per follower 1..N."""
    lo, hi = _CMAP_RANGE
    cols = colormaps[_CMAP](np.linspace(lo, hi, max(N, 1)))
    return ListedColormap(cols, name=f"followers{N}")


def _follower_colors(N: int) -> list:
    cmap = _follower_cmap(N)
    return [cmap(k) for k in range(N)]


def _agent_key(fig: Figure, axes: Sequence[Axes], N: int, leader: bool,
               extra: Sequence[Line2D] = ()) -> None:
    """Identify the curves: a legend for few followers, a discrete colorbar for many.

    The legend (leader, followers if few, ``extra`` handles) goes below the axes; with more
    than :data:`LEGEND_MAX_AGENTS` followers a colorbar "follower i" is added on the right.
    """
    handles: list[Line2D] = []
    if leader:
        handles.append(Line2D([], [], label="leader (agent 0)", **LEADER_STYLE))
    colors = _follower_colors(N)
    if N <= LEGEND_MAX_AGENTS:
        handles += [Line2D([], [], color=c, lw=1.6, label=f"follower {i}")
                    for i, c in enumerate(colors, start=1)]
    else:
        mid = colors[len(colors) // 2]
        handles.append(Line2D([], [], color=mid, lw=1.6, label=f"followers 1..{N} (colour)"))
        cmap = _follower_cmap(N)
        # one band per follower; beyond LINES_MAX_FOLLOWERS the same colours on a plain
        # linear scale (N bins of one width each: the same bar, without N boundaries for
        # every tick of every layout pass to go through)
        norm = (BoundaryNorm(np.arange(0.5, N + 1.5), cmap.N) if N <= LINES_MAX_FOLLOWERS
                else Normalize(0.5, N + 0.5))
        sm = ScalarMappable(norm=norm, cmap=cmap)
        step = max(1, int(math.ceil(N / 10)))
        ticks = sorted({1, N, *range(step, N + 1, step)})
        cb = fig.colorbar(sm, ax=list(axes), ticks=ticks, fraction=0.03, pad=0.01,
                          aspect=40)
        cb.set_label("follower i")
    handles += list(extra)
    _bottom_legend(fig, handles)


def _bottom_legend(fig: Figure, handles: Sequence[Line2D]) -> None:
    """A frameless legend below the axes (the suptitle keeps the top)."""
    if not handles:
        return
    longest = max(len(h.get_label()) for h in handles)
    ncols = min(len(handles), max(1, int(105 // (longest + 6))), 6)
    fig.legend(handles=list(handles), loc="outside lower center", ncols=ncols,
               frameon=False, fontsize="small")


def _plot_followers(ax: Axes, t: np.ndarray, Y: np.ndarray, steps: bool = False,
                    **kw) -> None:
    """Curves Y[:, k] for followers k = 1..N (Y has one column per follower).

    Up to :data:`LINES_MAX_FOLLOWERS` followers each curve is a line of its own; beyond,
    all of them are one :class:`~matplotlib.collections.LineCollection` with the same
    colours, width, style and order (:func:`_follower_collection`): the same picture, one
    artist instead of N (at N = 1000 the figures of ``lpv simulate`` took 27 s as lines).
    """
    colors = _follower_colors(Y.shape[1])
    if Y.shape[1] > LINES_MAX_FOLLOWERS:
        _follower_collection(ax, t, Y, colors, steps, **kw)
        return
    ds = "steps-post" if steps else "default"
    for k in range(Y.shape[1]):
        ax.plot(t, Y[:, k], color=colors[k], lw=FOLLOWER_LW, drawstyle=ds, **kw)


def _follower_collection(ax: Axes, t: np.ndarray, Y: np.ndarray, colors: list,
                         steps: bool = False, ls: str = "-", **kw) -> None:
    """The curves of :func:`_plot_followers` as one collection.

    A "steps-post" curve is drawn as the vertices of its staircase; the axes' data
    limits come from the finite values only (as a line's do).
    """
    t = np.asarray(t, dtype=float)
    Y = np.asarray(Y, dtype=float)
    if steps and t.size > 1:  # (t_k, y_k), (t_k+1, y_k), (t_k+1, y_k+1), ...
        t = np.repeat(t, 2)[1:]
        Y = np.repeat(Y, 2, axis=0)[:-1]
    segs = np.stack([np.broadcast_to(t[:, None], Y.shape), Y], axis=-1).transpose(1, 0, 2)
    kw.setdefault("zorder", Line2D.zorder)  # where the lines were: above the grid
    lc = LineCollection(list(segs), colors=colors, linewidths=FOLLOWER_LW, linestyles=ls,
                        **kw)
    ax.add_collection(lc, autolim=False)
    finite = np.isfinite(Y)
    if finite.any():
        ys = Y[finite]
        ts = np.broadcast_to(t[:, None], Y.shape)[finite]
        ax.update_datalim([(float(ts.min()), float(ys.min())), (float(ts.max()), float(ys.max()))])
        ax.autoscale_view()


def _finish_axes(ax: Axes, t: np.ndarray, zero_line: bool = False) -> None:
    if len(t):
        ax.set_xlim(float(t[0]), float(t[-1]))
    ax.grid(True, alpha=0.3)
    if zero_line:
        ax.axhline(0.0, color="0.5", lw=0.8, zorder=0)


def _is_msd(n: int) -> bool:
    """Physical (mass-spring-damper) labels are used for two-dimensional agent states."""
    return n == 2


def _state_label(n: int, c: int, error: bool = False) -> str:
    """Axis label of state (or tracking error) component ``c``."""
    sym = "e" if error else "x"
    if _is_msd(n):
        name = ["displacement", "velocity"][c]
        unit = ["m", "m/s"][c]
        if error:
            return f"relative {name} $e_{{i,{c + 1}}}$ [{unit}]"
        sym_name = r"$\alpha_i$" if c == 0 else r"$\dot\alpha_i$"
        return f"{name} {sym_name} [{unit}]"
    return f"${sym}_{{i,{c + 1}}}$"


def _accel_comp(n: int) -> int:
    return 1 if n >= 2 else 0


def _accel_label(n: int) -> str:
    if _is_msd(n):
        return r"acceleration $\ddot\alpha_i$ [m/s$^2$]"
    return rf"$\dot x_{{i,{_accel_comp(n) + 1}}}$"


def _control_label(n: int, p: int, ch: int | None = None) -> str:
    sub = "i" if ch is None or p == 1 else f"i,{ch + 1}"
    return f"control $u_{{{sub}}}$ [N]" if _is_msd(n) else f"$u_{{{sub}}}$"


def _run_label(res: SimResult) -> str:
    """Short description of a run, e.g. 'interpolated gains, continuous time'."""
    if res.kind == "open_loop" or res.mode == "none":
        return "without control (open loop)"
    gains = {"interpolated": "continuous (interpolated) gains",
             "switching": "switching gains"}.get(res.mode, f"{res.mode} gains")
    if res.kind == "sampled":
        h = f", sampled h = {res.period:g} s" if res.period else ", sampled"
        return gains + h
    return gains


def _cap(s: str) -> str:
    return s[:1].upper() + s[1:]


def _j_text(J: float) -> str:
    if J is None or (isinstance(J, float) and math.isnan(J)):
        return ""
    return "J = inf (diverged)" if math.isinf(J) else f"J = {J:.4g}"


def _draw_controls(ax: Axes, res: SimResult) -> None:
    """Follower controls u_i (all input channels, distinguished by line style)."""
    p = res.U.shape[2]
    styles = ["-", "--", ":", "-."]
    for ch in range(p):
        _plot_followers(ax, res.t, res.U[:, 1:, ch], steps=res.kind == "sampled",
                        ls=styles[ch % len(styles)])


def _control_series(res: SimResult) -> np.ndarray:
    return res.U[:, 1:, :].reshape(len(res.t), -1)


def _plot_controls(ax: Axes, res: SimResult, title: str) -> None:
    _draw_controls(ax, res)
    j = _j_text(res.J)
    ax.set_title(f"{title}{', ' + j if j else ''}", fontsize="medium")
    ax.set_ylabel(_control_label(res.X.shape[2], res.U.shape[2]))
    _finish_axes(ax, res.t, zero_line=True)


def _draw_accelerations(ax: Axes, res: SimResult) -> None:
    c = _accel_comp(res.X.shape[2])
    _plot_followers(ax, res.t, res.dX[:, 1:, c])
    ax.plot(res.t, res.dX[:, 0, c], **LEADER_STYLE)


def _accel_series(res: SimResult) -> np.ndarray:
    return res.dX[:, :, _accel_comp(res.X.shape[2])]


def _plot_accelerations(ax: Axes, res: SimResult, title: str) -> None:
    """Accelerations (derivative of the velocity component) of the leader and followers."""
    _draw_accelerations(ax, res)
    ax.set_title(title, fontsize="medium")
    ax.set_ylabel(_accel_label(res.X.shape[2]))
    _finish_axes(ax, res.t, zero_line=True)


# inset candidates (axes fraction: x0, y0, width, height); upper right first
_INSET_BOXES = ((0.42, 0.43, 0.56, 0.44), (0.42, 0.07, 0.56, 0.44),
                (0.42, 0.56, 0.56, 0.32), (0.42, 0.07, 0.56, 0.32))
_INSET_MARGIN = (0.07, 0.09)  # room for the inset's tick labels (left, bottom)


def _settle_time(t: np.ndarray, Y: np.ndarray, frac: float) -> float | None:
    """First time after which every |Y| stays below ``frac`` of the overall peak."""
    a = np.abs(np.where(np.isfinite(Y), Y, 0.0)).max(axis=1)
    peak = float(a.max()) if a.size else 0.0
    if peak <= 0.0:
        return None
    later_max = np.maximum.accumulate(a[::-1])[::-1]
    ok = np.nonzero(later_max <= frac * peak)[0]
    return float(t[ok[0]]) if ok.size else None


def _add_zoom_insets(axes: Sequence[Axes], runs: Sequence[SimResult], draw, series,
                     frac: float = 0.15) -> None:
    """Zoom insets on the tails when an initial transient dominates the y-range.

    For every axes/run pair, the tail after the (latest) settle time is redrawn in an inset
    with common y-limits, placed in the upper or lower right where it hides no data; no
    inset is added when the transient takes more than half the horizon or no place is free.
    """
    starts = []
    for res in runs:
        ts = _settle_time(res.t, series(res), frac)
        span = float(res.t[-1] - res.t[0]) if len(res.t) > 1 else 0.0
        if ts is None or span <= 0.0 or ts - res.t[0] > 0.5 * span or ts <= res.t[0]:
            return
        starts.append(ts)
    t0 = max(starts)
    tails = [series(r)[r.t >= t0] for r in runs]
    lo = min(float(np.nanmin(y)) for y in tails)
    hi = max(float(np.nanmax(y)) for y in tails)
    pad = 0.1 * (hi - lo) if hi > lo else max(abs(hi), 1e-12) * 0.1
    ylim = (lo - pad, hi + pad)
    for ax, res in zip(axes, runs):
        box = _free_box(ax, res.t, series(res))
        if box is None:
            continue
        ins = ax.inset_axes(box)
        draw(ins, res)
        ins.set_xlim(t0, float(res.t[-1]))
        ins.set_ylim(*ylim)
        ins.axhline(0.0, color="0.5", lw=0.8, zorder=0)
        ins.grid(True, alpha=0.3)
        ins.tick_params(labelsize=7)
        ins.set_title(f"zoom: t \u2265 {t0:.2g} s", fontsize="x-small", pad=2)
        ins.patch.set_alpha(0.92)


def _free_box(ax: Axes, t: np.ndarray, Y: np.ndarray) -> tuple[float, ...] | None:
    """The first inset box (axes fraction) that covers no plotted point, or None."""
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    mx, my = _INSET_MARGIN
    for bx, by, bw, bh in _INSET_BOXES:
        xa, xb = x0 + (bx - mx) * (x1 - x0), x0 + (bx + bw) * (x1 - x0)
        ya, yb = y0 + (by - my) * (y1 - y0), y0 + (by + bh + 0.06) * (y1 - y0)
        sel = (t >= xa) & (t <= xb)
        inside = (Y[sel] >= ya) & (Y[sel] <= yb)
        if not inside.any():
            return (bx, by, bw, bh)
    return None


def _channel_handles(p: int) -> list[Line2D]:
    if p <= 1:
        return []
    styles = ["-", "--", ":", "-."]
    return [Line2D([], [], color="0.3", ls=styles[ch % 4], label=f"input channel {ch + 1}")
            for ch in range(p)]
