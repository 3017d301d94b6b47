# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The paper's figures as PNG files, drawn from :class:`~lpv_core.simulate.SimResult` runs.

* :func:`paper_figures`: Figs. trackingerror, trajectory, distance, control_signals and
  acce of the paper from an interpolated run, an optional switching run and an optional
  open-loop run.
* :func:`comparison_figure`: control signals and accelerations of two runs side by side.
* :func:`monte_carlo_figure`: histogram of the cost J over random draws against the
  Theorem 2 bound.
* :func:`schedule_figure`: the entries of the gain K(rho) against rho with the design and
  corner points, optionally with the switching gain overlaid.

Conventions: agent 0 is the leader.  State component 0 is drawn as the "position" and
component 1 (if any) as the "velocity"; the acceleration panels show the derivative of
component 1 (of component 0 when n = 1).  Physical names and units (m, m/s, m/s^2, N) are
used when n = 2 (the mass-spring-damper chain of the paper), generic symbols otherwise.

Only the object-oriented Matplotlib API with the non-interactive Agg canvas is used (no
``pyplot``), so nothing here touches global figure state or needs a display.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.lines import Line2D

from .plot_style import (
    LEADER_STYLE,
    _accel_series,
    _add_zoom_insets,
    _agent_key,
    _bottom_legend,
    _cap,
    _channel_handles,
    _control_series,
    _draw_accelerations,
    _draw_controls,
    _finish_axes,
    _follower_colors,
    _is_msd,
    _new_figure,
    _plot_accelerations,
    _plot_controls,
    _plot_followers,
    _run_label,
    _save,
    _state_label,
    _title,
)
from .simulate import SimResult

__all__ = ["paper_figures", "comparison_figure", "monte_carlo_figure", "schedule_figure",
           "FIGURE_FILES"]

#: figure key -> file name written by :func:`paper_figures` (paper label in the comment).
FIGURE_FILES: dict[str, str] = {
    "tracking_errors": "tracking_errors.png",        # Fig. trackingerror
    "trajectories": "trajectories.png",              # Fig. trajectory
    "relative_distances": "relative_distances.png",  # Fig. distance
    "control_signals": "control_signals.png",        # Fig. control_signals
    "accelerations": "accelerations.png",            # Fig. acce
}


def _fig_tracking_errors(res: SimResult, path: Path, prefix: str) -> str:
    E = res.errors
    n, N = E.shape[2], E.shape[1]
    comps = list(range(min(n, 2)))
    fig, axes = _new_figure(len(comps))
    for row, c in enumerate(comps):
        ax = axes[row, 0]
        _plot_followers(ax, res.t, E[:, :, c])
        ax.set_ylabel(_state_label(n, c, error=True))
        _finish_axes(ax, res.t, zero_line=True)
    axes[-1, 0].set_xlabel("time t [s]")
    _agent_key(fig, axes[:, 0], N, leader=False)
    fig.suptitle(_title(prefix, r"Tracking errors $e_i = x_0 - x_i$ of the followers, "
                        + _run_label(res)))
    return _save(fig, path)


def _fig_trajectories(res: SimResult, path: Path, prefix: str) -> str:
    n, N = res.X.shape[2], res.X.shape[1] - 1
    comps = list(range(min(n, 2)))
    fig, axes = _new_figure(len(comps))
    for row, c in enumerate(comps):
        ax = axes[row, 0]
        _plot_followers(ax, res.t, res.X[:, 1:, c])
        ax.plot(res.t, res.X[:, 0, c], **LEADER_STYLE)
        ax.set_ylabel(_state_label(n, c))
        _finish_axes(ax, res.t)
    axes[-1, 0].set_xlabel("time t [s]")
    _agent_key(fig, axes[:, 0], N, leader=True)
    fig.suptitle(_title(prefix, f"Trajectories of the leader and followers, {_run_label(res)}"))
    return _save(fig, path)


def _fig_relative_distances(res: SimResult, path: Path, prefix: str) -> str:
    D = res.rel_distance
    n, N = res.X.shape[2], D.shape[1]
    h = float(res.headway)
    fig, axes = _new_figure(1, height=4.6)
    ax = axes[0, 0]
    _plot_followers(ax, res.t, D)
    ax.axhline(h, color="0.25", ls="--", lw=1.2, zorder=4)
    extra = [Line2D([], [], color="0.25", ls="--", lw=1.2, label=f"headway h = {h:g}")]
    finite = np.isfinite(D)
    if finite.any():
        Dm = np.where(finite, D, np.nan)
        unit = " m" if _is_msd(n) else ""
        for fn, marker, color, name in ((np.nanargmin, "v", "tab:red", "min"),
                                        (np.nanargmax, "^", "tab:blue", "max")):
            k, i = np.unravel_index(fn(Dm), Dm.shape)
            val = float(Dm[k, i])
            ax.plot(res.t[k], val, marker=marker, ms=10, color=color, mec="white", mew=1.0,
                    ls="none", zorder=6)
            extra.append(Line2D([], [], marker=marker, ms=9, color=color, ls="none",
                                label=f"{name} {val:.4g}{unit} (follower {i + 1}, "
                                      f"t = {res.t[k]:.3g} s)"))
    ax.margins(y=0.08)
    if _is_msd(n):
        ax.set_ylabel(r"$\alpha_i - \alpha_{i-1} + h$ [m]")
    else:
        ax.set_ylabel(r"$x_{i,1} - x_{i-1,1} + h$")
    ax.set_xlabel("time t [s]")
    _finish_axes(ax, res.t)
    _agent_key(fig, [ax], N, leader=False, extra=extra)
    fig.suptitle(_title(prefix, f"Distances between consecutive agents, {_run_label(res)}"))
    return _save(fig, path)


def _fig_control_signals(interp: SimResult, switching: SimResult | None, path: Path,
                         prefix: str) -> str:
    runs = [(interp, _cap(_run_label(interp)))]
    if switching is not None:
        runs.append((switching, _cap(_run_label(switching))))
    fig, axes = _new_figure(len(runs), sharey=True)
    for row, (res, title) in enumerate(runs):
        _plot_controls(axes[row, 0], res, title)
    _add_zoom_insets(axes[:, 0], [r for r, _ in runs], _draw_controls, _control_series)
    axes[-1, 0].set_xlabel("time t [s]")
    N, p = interp.U.shape[1] - 1, interp.U.shape[2]
    _agent_key(fig, axes[:, 0], N, leader=False, extra=_channel_handles(p))
    fig.suptitle(_title(prefix, "Control signals of the followers"))
    return _save(fig, path)


def _fig_accelerations(open_loop: SimResult | None, interp: SimResult,
                       switching: SimResult | None, path: Path, prefix: str) -> str:
    runs = []
    if open_loop is not None:
        runs.append((open_loop, "Without control forces"))
    runs.append((interp, "With control: " + _run_label(interp)))
    if switching is not None:
        runs.append((switching, "With control: " + _run_label(switching)))
    fig, axes = _new_figure(len(runs))
    for row, (res, title) in enumerate(runs):
        _plot_accelerations(axes[row, 0], res, title)
        _add_zoom_insets([axes[row, 0]], [res], _draw_accelerations, _accel_series)
    axes[-1, 0].set_xlabel("time t [s]")
    _agent_key(fig, axes[:, 0], interp.X.shape[1] - 1, leader=True)
    fig.suptitle(_title(prefix, "Accelerations of the agents"))
    return _save(fig, path)


def paper_figures(interp: SimResult, switching: SimResult | None, open_loop: SimResult | None,
                  out_dir: str | Path, title_prefix: str = "") -> dict[str, str]:
    """Write the paper's simulation figures as PNG files.

    Parameters
    ----------
    interp : SimResult
        Closed loop with the interpolated (continuous) gain schedule; drives the tracking
        error, trajectory and distance figures.
    switching : SimResult or None
        Closed loop with the switching gains (bottom panel of the control signals and of
        the accelerations); skipped when None.
    open_loop : SimResult or None
        Run without control forces (top panel of the accelerations); skipped when None.
    out_dir : str or Path
        Directory for the PNG files (created if missing).
    title_prefix : str, optional
        Text put before every figure title (e.g. the scenario name).

    Returns
    -------
    dict of str to str
        Figure key -> file name inside ``out_dir`` (see :data:`FIGURE_FILES`):
        ``tracking_errors`` (Fig. trackingerror), ``trajectories`` (Fig. trajectory),
        ``relative_distances`` (Fig. distance), ``control_signals`` (Fig. control_signals)
        and ``accelerations`` (Fig. acce).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    f = FIGURE_FILES
    _fig_tracking_errors(interp, out / f["tracking_errors"], title_prefix)
    _fig_trajectories(interp, out / f["trajectories"], title_prefix)
    _fig_relative_distances(interp, out / f["relative_distances"], title_prefix)
    _fig_control_signals(interp, switching, out / f["control_signals"], title_prefix)
    _fig_accelerations(open_loop, interp, switching, out / f["accelerations"], title_prefix)
    return dict(f)


def comparison_figure(a: SimResult, b: SimResult, out_path: str | Path,
                      labels: tuple[str, str] = ("interpolated", "switching")) -> str:
    """Control signals (top row) and accelerations (bottom row) of two runs side by side.

    Parameters
    ----------
    a, b : SimResult
        The two runs (left and right column), e.g. interpolated and switching gains.
    out_path : str or Path
        PNG file to write.
    labels : tuple of str, optional
        Column headings for ``a`` and ``b``.

    Returns
    -------
    str
        The path written.
    """
    fig, axes = _new_figure(2, 2, height=7.0, sharex=True, sharey="row")
    for col, (res, lab) in enumerate(zip((a, b), labels)):
        _plot_controls(axes[0, col], res, f"{lab}: control signals")
        _plot_accelerations(axes[1, col], res, f"{lab}: accelerations")
        axes[1, col].set_xlabel("time t [s]")
        if col:
            axes[0, col].set_ylabel("")
            axes[1, col].set_ylabel("")
    _add_zoom_insets(axes[0], [a, b], _draw_controls, _control_series)
    _add_zoom_insets(axes[1], [a, b], _draw_accelerations, _accel_series)
    N, p = a.U.shape[1] - 1, a.U.shape[2]
    _agent_key(fig, axes.ravel(), N, leader=True, extra=_channel_handles(p))
    fig.suptitle(f"Comparison: {labels[0]} vs {labels[1]}")
    return _save(fig, Path(out_path))


def monte_carlo_figure(J_values: Sequence[float], bound: float | None,
                       out_path: str | Path) -> str:
    """Histogram of the cost J over random draws with the Theorem 2 bound.

    Parameters
    ----------
    J_values : sequence of float
        J of each draw; non-finite values (diverged runs) are counted in the title.
    bound : float or None
        Guaranteed bound on J (vertical line labelled "Theorem 2 bound"); omitted if None.
    out_path : str or Path
        PNG file to write.

    Returns
    -------
    str
        The path written.
    """
    J = np.asarray(list(J_values), dtype=float)
    good = J[np.isfinite(J)]
    fig, axes = _new_figure(1, height=4.4)
    ax = axes[0, 0]
    if good.size:
        bins = min(40, max(5, int(np.ceil(np.sqrt(good.size)))))
        lo, hi = float(good.min()), float(good.max())
        if hi - lo <= 1e-12 * max(1.0, abs(hi)):
            lo, hi = lo - 0.5 * max(abs(lo) * 1e-3, 1e-9), hi + 0.5 * max(abs(hi) * 1e-3, 1e-9)
        ax.hist(good, bins=bins, range=(lo, hi), color="tab:blue", alpha=0.75,
                edgecolor="white", label=f"J of {good.size} draws")
        ax.axvline(float(good.max()), color="tab:blue", ls=":", lw=1.3,
                   label=f"max J = {good.max():.4g}")
    else:
        ax.text(0.5, 0.5, "no finite J values", transform=ax.transAxes, ha="center",
                va="center")
    if bound is not None and np.isfinite(bound):
        ax.axvline(float(bound), color="tab:red", ls="--", lw=2.0,
                   label=f"Theorem 2 bound = {bound:.4g}")
    elif bound is not None:
        ax.text(0.99, 0.97, f"Theorem 2 bound = {bound}", transform=ax.transAxes,
                ha="right", va="top", color="tab:red")
    ax.set_xlabel("cost J")
    ax.set_ylabel("number of draws")
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", fontsize="small")
    bad = J.size - good.size
    note = f", {bad} diverged" if bad else ""
    fig.suptitle(f"Monte Carlo cost over {J.size} draws{note}")
    return _save(fig, Path(out_path))


def schedule_figure(rho_grid: Sequence[float] | np.ndarray, K_values: np.ndarray,
                    design_points: Sequence[float],
                    corners: Sequence[tuple[float, float]], out_path: str | Path,
                    switching: tuple[np.ndarray, np.ndarray] | None = None,
                    shape: tuple[int, int] | None = None) -> str:
    """The entries of the gain K(rho) against rho.

    Parameters
    ----------
    rho_grid : array_like, shape (L,)
        Scheduling parameter values.
    K_values : ndarray, shape (L, p*n)
        Row-major K(rho) at each grid value (as in the gain tables).
    design_points : sequence of float
        rho at which the LMIs were solved (solid vertical lines, markers on the curves).
    corners : sequence of (float, float)
        Interpolation windows [under, bar] (dashed vertical lines, shaded).
    out_path : str or Path
        PNG file to write.
    switching : (grid, values) or None, optional
        Switching gain table (repeated grid entries encode the jumps), drawn dashed.
    shape : (int, int) or None, optional
        (p, n) to label entries K[r, c]; by default entries are numbered 1..p*n
        (and labelled K[1, c] when there are at most two).

    Returns
    -------
    str
        The path written.
    """
    rho = np.asarray(rho_grid, dtype=float).ravel()
    K = np.asarray(K_values, dtype=float).reshape(len(rho), -1)
    order = np.argsort(rho, kind="stable")
    rho, K = rho[order], K[order]
    m = K.shape[1]
    if shape is None and m <= 2:
        shape = (1, m)

    def name(j: int) -> str:
        if shape is not None and shape[0] * shape[1] == m:
            r, c = divmod(j, shape[1])
            return f"$K_{{{r + 1}{c + 1}}}$"
        return f"K entry {j + 1}"

    per_axis = m <= 6
    fig, axes = _new_figure(m if per_axis else 1, height=None if per_axis else 5.0)
    colors = ["tab:blue"] * m if per_axis else _follower_colors(m)
    sw = None
    if switching is not None:
        sg = np.asarray(switching[0], dtype=float).ravel()
        sw = (sg, np.asarray(switching[1], dtype=float).reshape(len(sg), -1))
    dp = np.asarray(list(design_points), dtype=float)
    for j in range(m):
        ax = axes[j, 0] if per_axis else axes[0, 0]
        ax.plot(rho, K[:, j], color=colors[j], lw=1.8, label=None if per_axis else name(j))
        if dp.size:
            ax.plot(dp, np.interp(dp, rho, K[:, j]), "o", color=colors[j], ms=6, mec="black",
                    mew=0.8, zorder=5, clip_on=False)
        if sw is not None:
            ax.plot(sw[0], sw[1][:, j], color="tab:orange" if per_axis else colors[j],
                    ls="--", lw=1.5, zorder=4)
        if per_axis:
            ax.set_ylabel(name(j))
    for ax in axes[:, 0]:
        for r in dp:
            ax.axvline(r, color="0.2", lw=1.0, zorder=1)
        for lo, hi in corners:
            ax.axvspan(lo, hi, color="0.85", alpha=0.5, zorder=0, lw=0)
            for c in (lo, hi):
                ax.axvline(c, color="0.45", ls="--", lw=0.9, zorder=1)
        ax.set_xlim(float(rho[0]), float(rho[-1]))
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel(r"scheduling parameter $\rho$")
    if not per_axis:
        axes[0, 0].set_ylabel("K entries")
    handles = [
        Line2D([], [], color="tab:blue" if per_axis else "0.3", lw=1.8,
               label=r"interpolated $K(\rho)$"),
        Line2D([], [], color="0.2", lw=1.0, marker="o", mfc="0.6", mec="black",
               label="design points"),
        Line2D([], [], color="0.45", ls="--", lw=0.9,
               label="corner points (interpolation windows shaded)"),
    ]
    if sw is not None:
        handles.append(Line2D([], [], color="tab:orange" if per_axis else "0.3", ls="--",
                              lw=1.5, label="switching gains"))
    if not per_axis:
        axes[0, 0].legend(loc="best", fontsize="small", ncols=2)
    _bottom_legend(fig, handles)
    fig.suptitle(r"Gain schedule $K(\rho)$")
    return _save(fig, Path(out_path))
