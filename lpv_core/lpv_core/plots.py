# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The paper's figures as PNG files, drawn from :class:`~lpv_core.simulate.SimResult` runs.

* :func:`paper_figures`: Figs. trackingerror, trajectory, distance, control_signals and
  acce of the paper from an interpolated run, an optional switching run and an optional
  open-loop run.
* :func:`comparison_figure`: control signals and accelerations of two runs side by side.
* :func:`monte_carlo_figure`: histogram of the cost J over random draws against the
  Theorem 2 bound.
* :func:`schedule_figure`: every follower's gain entries K_i[r,c](rho) against rho with
  the design and corner points, optionally with the switching gains overlaid.
* :func:`rho_delta_figure`: rho(t) in Gamma and Delta(t) of every spring or edge.
* :func:`timing_figure`: a realtime run's latency, late controls and u age (run.json).

Symbols: h is the sampling period; the headway (the desired spacing) is delta_x.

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
           "rho_delta_figure", "timing_figure", "FIGURE_FILES"]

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
    dx = float(res.headway)  # delta_x: h names the sampling period alone
    fig, axes = _new_figure(1, height=4.6)
    ax = axes[0, 0]
    _plot_followers(ax, res.t, D)
    ax.axhline(dx, color="0.25", ls="--", lw=1.2, zorder=4)
    extra = [Line2D([], [], color="0.25", ls="--", lw=1.2,
                    label=rf"headway $\Delta x$ = {dx:g}")]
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
        ax.set_ylabel(r"$\alpha_i - \alpha_{i-1} + \Delta x$ [m]")
    else:
        ax.set_ylabel(r"$x_{i,1} - x_{i-1,1} + \Delta x$")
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
    """Histogram of the cost J over random draws, scaled to the draws, and the bound.

    The x-axis spans the draws (bars of a visible width however close they are); the
    Theorem 2 bound is a red line when it lies near them, else an arrow at the right edge
    with its value and how far it is (the bound is often far above every draw).

    Parameters
    ----------
    J_values : sequence of float
        J of each draw; non-finite values (diverged runs) are counted in the title.
    bound : float or None
        Guaranteed bound on J (eq. cost function TH2); omitted if None.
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
    finite_bound = bound is not None and np.isfinite(bound)
    if good.size:
        lo, hi = float(good.min()), float(good.max())
        span = hi - lo
        pad = max(0.15 * span, 1e-3 * max(abs(hi), 1e-9))  # a visible width for one value
        bins = min(40, max(5, int(np.ceil(np.sqrt(good.size)))))
        rng = (lo, hi) if span > 0 else (lo - pad / 2, hi + pad / 2)
        bins = bins if span > 0 else 1  # equal values: one bar half the axis wide
        ax.hist(good, bins=bins, range=rng, color="tab:blue", alpha=0.8,
                edgecolor="white", label=f"J of {good.size} draws")
        ax.axvline(hi, color="tab:blue", ls=":", lw=1.3, label=f"max J = {hi:.4g}")
        xlim = [lo - pad, hi + pad]
        near = finite_bound and lo - 3 * pad <= bound <= hi + 3 * pad
        if near:  # the bound on the same scale as the draws
            xlim = [min(xlim[0], bound - pad), max(xlim[1], bound + pad)]
        ax.set_xlim(*xlim)
    else:
        near = finite_bound
        ax.text(0.5, 0.5, "no finite J values", transform=ax.transAxes, ha="center",
                va="center")
    if finite_bound and near:
        ax.axvline(float(bound), color="tab:red", ls="--", lw=2.0,
                   label=f"Theorem 2 bound = {bound:.4g}")
    elif finite_bound:  # far from the draws: an arrow off the right (or left) edge
        right = bound > good.max()
        ratio = f"{bound / good.max():.3g} x max J" if right and good.max() > 0 else "off scale"
        ax.annotate(f"Theorem 2 bound = {bound:.4g}\n({ratio}, off scale)",
                    xy=(1.0 if right else 0.0, 0.82), xycoords="axes fraction",
                    xytext=(0.97 if right else 0.03, 0.82), textcoords="axes fraction",
                    ha="right" if right else "left", va="center", color="tab:red",
                    arrowprops={"arrowstyle": "->", "color": "tab:red"})
        ax.plot([], [], color="tab:red", ls="--", lw=2.0,
                label=f"Theorem 2 bound = {bound:.4g} (off scale)")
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


#: At most this many followers' gains are drawn; more are chosen evenly by vartheta_i.
MAX_GAIN_FOLLOWERS = 6


def _gain_followers(followers: dict | None) -> list[tuple[list[int], float]]:
    """The followers whose K_i = K(rho) / vartheta_i are drawn: (ids, vartheta) per curve.

    Followers with the same vartheta_i have the same gain and share one curve; of more
    distinct gains than :data:`MAX_GAIN_FOLLOWERS`, the smallest, the largest and evenly
    spaced ones between are drawn.
    """
    if not followers:
        return [([], 1.0)]
    groups: dict[float, list[int]] = {}
    for i, v in sorted(followers.items()):
        groups.setdefault(round(float(v), 12), []).append(int(i))
    keys = sorted(groups)
    if len(keys) > MAX_GAIN_FOLLOWERS:
        pick = np.unique(np.linspace(0, len(keys) - 1, MAX_GAIN_FOLLOWERS).round().astype(int))
        keys = [keys[k] for k in pick]
    return [(groups[k], k) for k in keys]


def _ids(ids: list[int]) -> str:
    return ", ".join(str(i) for i in ids) if len(ids) <= 4 else \
        f"{ids[0]}, {ids[1]}, ..., {ids[-1]} ({len(ids)} followers)"


def schedule_figure(rho_grid: Sequence[float] | np.ndarray, K_values: np.ndarray,
                    design_points: Sequence[float],
                    corners: Sequence[tuple[float, float]], out_path: str | Path,
                    switching: tuple[np.ndarray, np.ndarray] | None = None,
                    shape: tuple[int, int] | None = None,
                    followers: dict[int, float] | None = None) -> str:
    """Every follower's gain entries K_i[r, c](rho) against rho, one panel per entry.

    K_i = K(rho) / vartheta_i (eq. final gain): the followers' gains differ by their
    vartheta_i, so each drawn follower is a curve of its own colour, named ``K_i[r,c]``
    with i the follower and [r, c] the entry.  The interpolation windows are a band at
    the bottom of each panel (and dashed corner lines), never a shade over the curves.

    Parameters
    ----------
    rho_grid : array_like, shape (L,)
        Scheduling parameter values.
    K_values : ndarray, shape (L, p*n)
        Row-major K(rho) at each grid value (the gain tables before 1 / vartheta_i).
    design_points : sequence of float
        rho at which the LMIs were solved (solid vertical lines, markers on the curves).
    corners : sequence of (float, float)
        Interpolation windows [under, bar] (the band at the axis and dashed lines).
    out_path : str or Path
        PNG file to write.
    switching : (grid, values) or None, optional
        Switching gain table (repeated grid entries encode the jumps), drawn dashed.
    shape : (int, int) or None, optional
        (p, n) to name entries [r, c]; by default entries are numbered 1..p*n.
    followers : dict of int to float, optional
        Follower id -> vartheta_i; at most :data:`MAX_GAIN_FOLLOWERS` distinct gains are
        drawn (:func:`_gain_followers`).  None draws K(rho) itself, named ``K[r,c]``.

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

    def entry(j: int) -> str:
        if shape is not None and shape[0] * shape[1] == m:
            r, c = divmod(j, shape[1])
            return f"[{r + 1},{c + 1}]"
        return f"[{j + 1}]"

    curves = _gain_followers(followers)
    per_axis = m <= 6
    entries = list(range(m)) if per_axis else [0]
    fig, axes = _new_figure(len(entries), height=None if per_axis else 5.0)
    colors = _follower_colors(len(curves)) if len(curves) > 1 else ["tab:blue"]
    sw = None
    if switching is not None:
        sg = np.asarray(switching[0], dtype=float).ravel()
        sw = (sg, np.asarray(switching[1], dtype=float).reshape(len(sg), -1))
    dp = np.asarray(list(design_points), dtype=float)
    sub = "i" if followers else ""
    for row, j in enumerate(entries):
        ax = axes[row, 0]
        for (ids, theta), color in zip(curves, colors):
            y = K[:, j] / theta
            name = f"$K_{{{_ids(ids)}}}${entry(j)}" if ids else f"$K${entry(j)}"
            ax.plot(rho, y, color=color, lw=1.8, label=name, zorder=3)
            if dp.size:
                ax.plot(dp, np.interp(dp, rho, y), "o", color=color, ms=5, mec="black",
                        mew=0.7, zorder=5, clip_on=False)
            if sw is not None:
                ax.plot(sw[0], sw[1][:, j] / theta, color=color, ls="--", lw=1.1, zorder=4,
                        alpha=0.8)
        ax.set_ylabel(f"$K_{{{sub}}}${entry(j)}" if sub else f"$K${entry(j)}")
        if len(curves) > 1:
            ax.legend(loc="best", fontsize="x-small", ncols=min(3, len(curves)))
    for ax in axes[:, 0]:
        for r in dp:
            ax.axvline(r, color="0.2", lw=1.0, zorder=1)
        for lo, hi in corners:  # a band at the axis: it hides no curve
            ax.axvspan(lo, hi, ymin=0.0, ymax=0.04, color="tab:olive", alpha=0.6, lw=0,
                       zorder=2)
            for c in (lo, hi):
                ax.axvline(c, color="0.6", ls="--", lw=0.8, zorder=1)
        ax.set_xlim(float(rho[0]), float(rho[-1]))
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel(r"scheduling parameter $\rho$")
    handles = [
        Line2D([], [], color="0.3", lw=1.8,
               label=(r"interpolated $K_i(\rho) = K(\rho) / \vartheta_i$" if followers
                      else r"interpolated $K(\rho)$")),
        Line2D([], [], color="0.2", lw=1.0, marker="o", mfc="0.6", mec="black",
               label="design points"),
        Line2D([], [], color="tab:olive", lw=6, alpha=0.6,
               label="interpolation windows (corners dashed)"),
    ]
    if sw is not None:
        handles.append(Line2D([], [], color="0.3", ls="--", lw=1.1, label="switching gains"))
    _bottom_legend(fig, handles)
    shown = sum(len(ids) for ids, _ in curves)
    fig.suptitle(r"Gain schedule $K_i(\rho)$ of " + (
        f"{shown} followers ({len(curves)} distinct gains)" if followers else "the design")
        + ("" if per_axis else f", entry {entry(0)} of {m}"))
    return _save(fig, Path(out_path))


#: At most this many ||Delta(t)|| curves are drawn; of more distinct ones, evenly chosen.
MAX_DELTA_CURVES = 12


def _delta_curves(D: np.ndarray, limit: int = MAX_DELTA_CURVES) -> tuple[list[int], int]:
    """The columns of ``D`` (one per spring or edge) drawn, and how many distinct there are.

    Keys whose ||Delta(t)|| is the same at every time share one curve (the first key of
    each); of more distinct curves than ``limit``, those of the smallest and largest mean
    and evenly spaced ones between (by mean) are drawn.
    """
    firsts: dict[bytes, int] = {}
    for k, col in enumerate(np.ascontiguousarray(D.T)):
        firsts.setdefault(col.tobytes(), k)
    keys = sorted(firsts.values())
    distinct = len(keys)
    if distinct > limit:
        by_mean = sorted(keys, key=lambda k: (float(D[:, k].mean()), k))
        pick = np.unique(np.linspace(0, distinct - 1, limit).round().astype(int))
        keys = sorted(by_mean[p] for p in pick)
    return keys, distinct


def rho_delta_figure(sc, out_path: str | Path, delta=None, horizon: float | None = None,
                     design_points: Sequence[float] = ()) -> str:
    """rho(t) in Gamma (top) and Delta(t) of every spring or edge (bottom) over a run.

    Springs (or edges) with the same ||Delta(t)|| share one curve; of more than
    :data:`MAX_DELTA_CURVES` distinct curves, that many are drawn (:func:`_delta_curves`)
    in a grey band from the smallest to the largest ||Delta(t)|| of all.

    Parameters
    ----------
    sc : Scenario
        The scenario: rho(t) (Section 2.3) and its Gamma, the uncertainty model.
    out_path : str or Path
        PNG file to write.
    delta : DeltaSchedule, optional
        Delta(t) (eq. nb) to draw; default the scenario's.
    horizon : float, optional
        [s] (default the scenario's).
    design_points : sequence of float, optional
        Drawn as dotted levels on the rho panel.

    Returns
    -------
    str
        The path written.
    """
    from .model import DeltaSchedule

    delta = delta or DeltaSchedule(sc)
    T = horizon or sc.simulation.horizon
    t = np.linspace(0.0, T, 2001)
    fig, axes = _new_figure(2, height=6.0)
    ax = axes[0, 0]
    ax.axhspan(sc.gamma[0], sc.gamma[1], color="0.92", zorder=0, lw=0)
    ax.plot(t, np.asarray(sc.rho.value(t), dtype=float), color="tab:blue", lw=1.8,
            label=r"$\rho(t)$")
    for r in design_points:
        ax.axhline(r, color="0.4", ls=":", lw=0.9)
    ax.set_ylabel(r"$\rho(t)$")
    ax.set_title(rf"scheduling parameter, sup $|\dot\rho|$ = {sc.rho.sup_rate():.3g}; "
                 rf"$\Gamma$ = [{sc.gamma[0]:g}, {sc.gamma[1]:g}] shaded", fontsize="small")
    ax.grid(True, alpha=0.3)
    ax.set_xlim(0.0, T)
    ax = axes[1, 0]
    cuts = np.unique(np.concatenate([t, delta.breakpoints(0.0, T)]))
    # the norm of each key's Delta: one curve per spring (per: spring) or edge
    D = np.array([np.linalg.norm(delta.at(tt), axis=(1, 2)) for tt in cuts])
    first = [int(np.nonzero(delta.key_index == k)[0][0]) for k in range(delta.n_keys)]
    norms = D[:, first]
    curves, distinct = _delta_curves(norms)
    colors = _follower_colors(max(len(curves), 1))
    if distinct > len(curves):  # not every curve drawn: the band of all behind those drawn
        ax.fill_between(cuts, norms.min(axis=1), norms.max(axis=1), step="post",
                        color="0.85", lw=0, zorder=1)
    for k, color in zip(curves, colors):
        ax.step(cuts, norms[:, k], where="post", color=color, lw=1.2, zorder=2)
    ax.set_ylabel(r"$\|\Delta_{ij}(t)\|$")
    ax.set_xlabel("time t [s]")
    u = delta.u
    what = f"{len(curves)} curves"
    if len(curves) < delta.n_keys:
        what = (f"{delta.n_keys} {u['per']}s, {distinct} distinct curve"
                + ("s" if distinct > 1 else "")
                + (f", {len(curves)} drawn in the band of all" if distinct > len(curves)
                   else ""))
    ax.set_title(f"uncertainty: {u['model']}, class {u['class']}, one Delta per {u['per']}"
                 f" ({what})", fontsize="small")
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlim(0.0, T)
    ax.grid(True, alpha=0.3)
    fig.suptitle(rf"$\rho(t)$ and $\Delta(t)$ of {sc.name}")
    return _save(fig, Path(out_path))


def timing_figure(run: dict, out_path: str | Path) -> str | None:
    """A realtime run's timing from run.json: latency per window, late controls and u age.

    Panels: ``latency_ms_p50`` / ``latency_ms_p99`` of every window (``windows``) against
    its start and the period h; ``missed_per_agent`` (late controls per follower);
    ``u_age_steps_max`` (largest age of the held u per follower, in steps).

    Parameters
    ----------
    run : dict
        The run.json mapping (docs/run-report.md).
    out_path : str or Path
        PNG file to write.

    Returns
    -------
    str or None
        The path written; None if the run holds none of these figures.
    """
    windows = [w for w in run.get("windows") or [] if w.get("latency_ms_p50") is not None]
    late = {int(k): v for k, v in (run.get("missed_per_agent") or {}).items()}
    age = {int(k): v for k, v in (run.get("u_age_steps_max") or {}).items()}
    if not (windows or late or age):
        return None
    fig, axes = _new_figure(3, height=8.0, sharex=False)
    ax = axes[0, 0]
    h_ms = 1e3 * float(run.get("period") or 0.0)
    if windows:
        t0 = [float(w["t0"]) for w in windows]
        ax.plot(t0, [w["latency_ms_p50"] for w in windows], "o-", color="tab:blue",
                label="p50")
        ax.plot(t0, [w.get("latency_ms_p99") for w in windows], "s-", color="tab:red",
                label="p99")
        if h_ms:
            ax.axhline(h_ms, color="0.3", ls="--", lw=1.0, label=f"period h = {h_ms:g} ms")
        ax.legend(loc="best", fontsize="small")
    ax.set_xlabel("window start [s]")
    ax.set_ylabel("latency [ms]")
    ax.set_title("arrival of u after the plant's step", fontsize="small")
    for ax, data, label, what in ((axes[1, 0], late, "late controls", "late controls"),
                                  (axes[2, 0], age, "u age max [steps]", "largest u age")):
        ids = sorted(data)
        ax.bar(ids, [data[i] for i in ids], color="tab:orange" if data is late else
               "tab:purple")
        ax.set_ylabel(label)
        ax.set_xlabel("follower i")
        most = sum(data.values()) if data is late else max(data.values(), default=0)
        ax.set_title(f"{what} per follower ({'total' if data is late else 'max'} {most})"
                     if data else f"{what}: none recorded", fontsize="small")
    for ax in axes[:, 0]:
        ax.grid(True, alpha=0.3)
    frac = run.get("late_fraction")
    fig.suptitle(f"Timing of the realtime run of {run.get('scenario')}: "
                 f"{run.get('late_controls', 0)} late controls"
                 + (f" ({100 * frac:.3f} %)" if frac is not None else ""))
    return _save(fig, Path(out_path))
