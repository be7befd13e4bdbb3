"""Figures and a machine-readable summary of one run, from its MCAP recording or its in-process History.

Both sources go through the same :class:`~commnav_swarm.history.History`, so a report of an MCAP file and of the
in-process run it came from are identical.

* ``trajectories.png`` — workspace, obstacles, base, safe disc, the target's path, each robot's path (hollow start,
  filled end; dashed where it searched without a control) and the sweet-spot circle at the target's final position
  (the style of Figs. 3, 4, 7, 8);
* ``snr_map.png`` — the true SNR map to the base beside the map the base believed, unsafe regions in black (Fig. 5);
* ``maps.png`` — the true SNR map, the map the base believed at the start, the learned map at the end of the run and
  its predicted σ (``channel.knowledge = "learned"``; the fixed believed map otherwise);
* ``map_rmse.png`` — learned maps only (a fixed map's RMSE is one number, ``map_rmse_db`` in the summary): the
  believed map's RMSE against the true map over the workspace, against time;
* ``connectivity.png`` — per robot, uplink delivered/dropped over time and the running fraction connected;
* ``tracking.png`` — target estimation error with its 2σ band, and each robot's distance to the sweet spot;
* ``margin.png`` — the base link's mean-SNR margin over γ_t (``uplink_margin_db``, :mod:`commnav_swarm.metrics`):
  per robot its histogram over the second half of the run with the median and 5th percentile the summary reports,
  and along the trajectory (each robot's path coloured by its margin);
* ``comm_noise.png`` — under a noise receiver only: the noise on every measurement that reached the base against the
  SNR it was received at, the per-axis standard deviation in SNR bins beside the receiver's law σ_c(γ);
* ``summary.json`` — the keys of ``commnav sim --json`` plus dropped packets per robot and link.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from commnav_swarm import metrics
from commnav_swarm.history import BASE_CODE, History, believed_maps, map_errors_db, summary
from commnav_swarm.model.linalg2 import largest_eigenvalue
from commnav_swarm.paths import write_atomically
from commnav_swarm.summary import to_builtins


def subplots(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float], constrained_layout: bool = False,
             **kwargs: Any) -> tuple[Figure, Any]:  # fmt: skip
    """``pyplot.subplots`` without pyplot: a Figure of its own, never registered with pyplot, so drawing a figure
    changes none of the caller's global state (the backend, the current figure, the notebook's inline output).
    ``Figure.savefig`` renders PNG with Agg whatever backend is active."""
    fig = Figure(figsize=figsize, layout="constrained" if constrained_layout else None)
    return fig, fig.subplots(nrows, ncols, **kwargs)


FIGURES = ("trajectories.png", "snr_map.png", "maps.png", "connectivity.png", "tracking.png", "margin.png")
OUTPUTS = ("summary.json", *FIGURES, "map_rmse.png", "comm_noise.png")
"""Every file a report may write (the last two only for a learned map, and for noisy communication)."""
"""The figures of every report; ``map_rmse.png`` (a learned map) and ``comm_noise.png`` (a noise receiver) too when
they have something to show. Every plot against time has the run time in seconds (step k at k·dt_s) on its x axis:
:data:`TIME_AXIS`."""
TIME_AXIS = "time (s)"
DPI = 110


def load(source: Path | History) -> History:
    """A History from an MCAP file (a recording of `commnav up` or `commnav sim --record`), or as given."""
    if isinstance(source, History):
        return source
    from commnav_swarm.recording.mcap_log import read_history

    return read_history(Path(source))


def dropped_by_link(h: History) -> dict[str, dict[str, int]]:
    """Per robot, how many of the packets on each of its links were dropped (``"0->base"``, ``"base->0"``, …)."""
    links = h.links
    name = lambda code: "base" if code == BASE_CODE else str(int(code))  # noqa: E731
    drops: dict[str, Counter[str]] = {str(j): Counter() for j in range(h.robots)}
    for src, dst, ok in zip(links["src"], links["dst"], links["delivered"], strict=True):
        if ok:
            continue
        link = f"{name(src)}->{name(dst)}"
        for end in (src, dst):
            if end != BASE_CODE:
                drops[str(int(end))][link] += 1
    return {robot: dict(sorted(c.items())) for robot, c in drops.items()}


def run_summary(h: History) -> dict[str, Any]:
    """``commnav sim --json``'s summary (its mapping form) plus dropped packets per robot and link."""
    return {**to_builtins(summary(h)), "dropped_packets": dropped_by_link(h)}


def write_report(source: Path | History, out_dir: Path) -> dict[str, Any]:
    """Write every figure and ``summary.json`` into ``out_dir``; return the summary."""
    h = load(source)
    out_dir.mkdir(parents=True, exist_ok=True)
    result = run_summary(h)
    label = "--out"  # each file replaces the previous report's only once complete (a full disk: one line, no half file)
    write_atomically(out_dir / "summary.json", lambda f: f.write(json.dumps(result, indent=2)), label=label)
    for name, draw in (
        ("trajectories.png", plot_trajectories),
        ("snr_map.png", plot_snr_maps),
        ("maps.png", plot_learned_maps),
        *((("map_rmse.png", plot_map_rmse),) if h.env.scenario.channel.knowledge == "learned" else ()),
        ("connectivity.png", plot_connectivity),
        ("tracking.png", plot_tracking),
        ("margin.png", plot_margin),
        *((("comm_noise.png", plot_comm_noise),) if h.comm_noise_snr_db.size else ()),
    ):
        fig = draw(h)
        write_atomically(
            out_dir / name,
            lambda f, fig=fig: fig.savefig(f, format="png", dpi=DPI, bbox_inches="tight"),
            binary=True,
            label=label,
        )
    return result


# --- figures ---------------------------------------------------------------------------------------------------


_PALETTE = ("tab:blue", "tab:orange", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:gray")


def _robot_colors(n: int) -> list:
    """Distinct robot colours (green and black are the target's)."""
    if n <= len(_PALETTE):
        return list(_PALETTE[:n])
    cmap = matplotlib.colormaps["viridis"]
    return [cmap(j / max(n - 1, 1)) for j in range(n)]


def _zoom(ax, h: History) -> None:
    """Frame the action: the safe disc, every position and the target, with a margin, within the workspace."""
    env = h.env
    cx, cy = env.disc.center_m
    r = env.disc.radius_m
    pts = [h.positions_m.reshape(-1, 2), h.target_m, np.array([[cx - r, cy - r], [cx + r, cy + r]])]
    allp = np.vstack([p[~np.isnan(p[:, 0])] for p in pts])
    lo, hi = allp.min(axis=0) - 5.0, allp.max(axis=0) + 5.0
    half = max(hi - lo) / 2
    mid = (lo + hi) / 2
    R = env.scenario.workspace.radius_m * 1.02
    ax.set_xlim(max(-R, mid[0] - half), min(R, mid[0] + half))
    ax.set_ylim(max(-R, mid[1] - half), min(R, mid[1] + half))


def draw_world(ax, h: History, title: str | None = None) -> None:
    """Workspace, obstacles, base and safe disc on ``ax`` (equal aspect, metres)."""
    env, s = h.env, h.env.scenario
    R = s.workspace.radius_m
    ax.add_patch(Circle((0, 0), R, fill=False, color="black", lw=1.2))
    for o in s.obstacles:
        ax.add_patch(Circle(o.center_m, o.radius_m, color="0.55", zorder=2))
    ax.add_patch(Circle(env.disc.center_m, env.disc.radius_m, fill=False, ls="--", color="tab:cyan", lw=1.2))
    ax.plot(*s.base.position_m, marker="^", ms=11, color="black", ls="none", zorder=5)
    ax.set_xlim(-R * 1.02, R * 1.02)
    ax.set_ylim(-R * 1.02, R * 1.02)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title)


def plot_trajectories(h: History, title: str | None = None) -> Figure:
    s = h.env.scenario
    fig, ax = subplots(figsize=(7.5, 7.5))
    draw_world(ax, h, title or f"{s.name}: {s.mode}, seed {s.seed}, {h.steps} steps")
    K = h.steps
    colors = _robot_colors(h.robots)
    target = h.target_m[~np.isnan(h.target_m[:, 0])]
    if len(target):
        ax.plot(target[:, 0], target[:, 1], color="tab:green", lw=2.5, label="target path", zorder=4)
        ax.add_patch(Circle(target[-1], s.sensing.sweet_spot_radius_m, fill=False, ls=":", color="tab:green", lw=1.5))
        ax.plot(*target[-1], marker="x", color="tab:green", ms=9, mew=2, ls="none", zorder=7)
    for j in range(h.robots):
        q = h.positions_m[:, j, :]
        ok = ~np.isnan(q[:, 0])
        if not ok.any():
            continue
        searching = np.zeros(K + 1, dtype=bool)
        searching[1:] = ~h.controlled[:, j] & h.alive[:, j]  # the move into q[k+1] was a random-search step
        for k in range(K):
            if ok[k] and ok[k + 1]:
                ax.plot(
                    q[k : k + 2, 0],
                    q[k : k + 2, 1],
                    color=colors[j],
                    lw=1.0 if searching[k + 1] else 1.8,
                    ls=(0, (2, 2)) if searching[k + 1] else "-",
                    alpha=0.6 if searching[k + 1] else 1.0,
                )
        first, last = np.flatnonzero(ok)[[0, -1]]
        r = h.env.robot_radii_m[j]
        ax.add_patch(Circle(q[first], r, fill=False, color=colors[j], lw=1.5, zorder=6))
        ax.add_patch(Circle(q[last], r, color=colors[j], zorder=6))
    handles = [
        Line2D([], [], color="tab:green", lw=2, label="target path"),
        Line2D([], [], color="tab:green", ls=":", label="sweet spot at the end"),
        Line2D([], [], color="tab:cyan", ls="--", label="safe disc"),
        Line2D([], [], marker="^", color="black", ls="none", label="base station"),
        Line2D([], [], marker="o", mfc="none", color="0.3", ls="none", label="robot start"),
        Line2D([], [], marker="o", color="0.3", ls="none", label="robot end"),
        Line2D([], [], color="0.3", ls=(0, (2, 2)), label="random search (no control)"),
    ] + [Line2D([], [], color=colors[j], lw=2, label=f"robot {j}") for j in range(min(h.robots, 8))]
    _zoom(ax, h)
    ax.legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.9)
    return fig


def plot_snr_maps(h: History, title: str | None = None) -> Figure:
    env = h.env
    ch = env.channel
    threshold = env.scenario.channel.base_threshold_db
    R = env.scenario.workspace.radius_m
    grid = ch.grid.axis_m
    extent = (grid[0] - ch.grid.resolution_m / 2, grid[-1] + ch.grid.resolution_m / 2) * 2
    fig, axes = subplots(1, 2, figsize=(13, 5.8), constrained_layout=True)
    maps = ((ch.true_map_db(), "true SNR map"), (env.belief_map_db, "map the base believes"))
    vmin, vmax = threshold - 20, max(float(np.nanmax(m)) for m, _ in maps)
    for ax, (snr, label) in zip(axes, maps, strict=True):
        inside = np.hypot(*np.meshgrid(grid, grid)) <= R
        shown = np.ma.masked_where(~inside, snr)
        image = ax.imshow(shown, origin="lower", extent=extent, cmap="viridis", vmin=vmin, vmax=vmax)
        unsafe = np.ma.masked_where(~(inside & (snr <= threshold)), np.ones_like(snr))
        ax.imshow(unsafe, origin="lower", extent=extent, cmap=ListedColormap(["black"]), interpolation="nearest")
        draw_world(ax, h, label)
    cbar = fig.colorbar(image, ax=axes, shrink=0.85)
    cbar.set_label("SNR to the base (dB)")
    fig.suptitle(title or f"{env.scenario.name}: black = SNR ≤ γ_t = {threshold:g} dB (packets dropped)")
    return fig


def plot_learned_maps(h: History, title: str | None = None) -> Figure:
    """True map, believed map at the start, learned map at the end and its kriging σ, side by side (one colour
    scale for the three maps; σ on its own)."""
    env = h.env
    ch = env.channel
    threshold = env.scenario.channel.base_threshold_db
    grid = ch.grid.axis_m
    extent = (grid[0] - ch.grid.resolution_m / 2, grid[-1] + ch.grid.resolution_m / 2) * 2
    inside = env.workspace_cells
    maps = believed_maps(h, every=False)
    panels = [(ch.true_map_db(), "true SNR map"), (maps[0][1], "believed at the start")]
    sigma = None
    if env.prior_map is not None:
        from commnav_swarm.belief import learned_belief

        last = h.maps[-1] if h.maps else None
        model = env.prior_map if last is None or last.version == 0 else learned_belief(env.knowledge, last).learned
        mean, sigma = model.maps_db
        panels.append((mean, f"learned, step {last.step if last else 0} (version {last.version if last else 0})"))
    columns = len(panels) + (sigma is not None)  # the figure as wide as its panels: no empty gap
    fig, axes = subplots(1, columns, figsize=(5.2 * columns + 1.0, 5), constrained_layout=True, squeeze=False)
    vmin, vmax = threshold - 20, max(float(np.nanmax(m[inside])) for m, _ in panels)
    for ax, (snr, label) in zip(axes[0], panels, strict=False):
        image = ax.imshow(np.ma.masked_where(~inside, snr), origin="lower", extent=extent, cmap="viridis",
                          vmin=vmin, vmax=vmax)  # fmt: skip
        draw_world(ax, h, label)
    fig.colorbar(image, ax=axes[0, : len(panels)].tolist(), shrink=0.8).set_label("SNR to the base (dB)")
    if sigma is not None:
        ax = axes[0, -1]
        shown = ax.imshow(np.ma.masked_where(~inside, sigma), origin="lower", extent=extent, cmap="magma")
        draw_world(ax, h, "predicted σ of the learned map")
        fig.colorbar(shown, ax=ax, shrink=0.8).set_label("σ (dB)")
    fig.suptitle(title or f"{env.scenario.name}: channel.knowledge = {env.scenario.channel.knowledge}")
    return fig


def plot_map_rmse(h: History, title: str | None = None) -> Figure:
    """The believed map's RMSE against the true map over the workspace [dB], at every map the base held."""
    errors = map_errors_db(h)
    fig, ax = subplots(figsize=(8, 3.8), constrained_layout=True)
    dt_s = h.env.scenario.dt_s
    times = [k * dt_s for k, _ in errors]
    values = [e for _, e in errors]
    ax.step([*times, h.steps * dt_s], values + values[-1:], where="post", color="tab:blue", lw=1.6)
    ax.plot(times, values, "o", color="tab:blue")
    ax.set_xlabel(TIME_AXIS)
    ax.set_ylabel("map RMSE vs the true map (dB)")
    ax.set_ylim(0, max(values) * 1.15 + 0.1)
    ax.grid(alpha=0.3)
    ax.set_title(title or f"{h.env.scenario.name}: map error ({h.env.scenario.channel.knowledge} knowledge)")
    return fig


def plot_connectivity(h: History, title: str | None = None) -> Figure:
    K, n = h.steps, h.robots
    t = h.t_s
    up = h.uplink_delivered()
    fig, axes = subplots(n, 1, figsize=(10, 1.1 + 0.9 * n), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        alive = h.alive[:, j]
        strip = np.where(alive, np.where(up[:, j], 1.0, 0.0), np.nan)[None, :]
        ax.imshow(
            strip,
            aspect="auto",
            cmap="RdYlGn",
            vmin=0,
            vmax=1,
            interpolation="nearest",
            extent=(t[0] if K else 0, t[-1] if K else 1, 0, 1),
        )
        running = np.cumsum(h.connected[:, j]) / np.maximum(np.cumsum(alive), 1)  # connected_fraction's N_b[k]
        ax.plot(t, running, color="black", lw=1.5)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel(f"robot {j}", rotation=0, ha="right", va="center")
        ax.set_yticks([0, 1])
    axes[-1, 0].set_xlabel(TIME_AXIS)
    axes[0, 0].set_title(
        title or "uplink to the base: green delivered, red dropped; line = fraction connected (fused) so far"
    )
    return fig


def plot_tracking(h: History, title: str | None = None) -> Figure:
    t = h.t_s
    err = np.linalg.norm(h.estimate_m - h.target_m, axis=1)
    P = h.covariance_m2
    with np.errstate(invalid="ignore"):
        largest = largest_eigenvalue(P[:, 0, 0], P[:, 0, 1], P[:, 1, 1])
    fig, (top, bottom) = subplots(2, 1, figsize=(10, 7), sharex=True, constrained_layout=True)
    top.fill_between(t, 0, 2 * np.sqrt(largest), color="tab:blue", alpha=0.25, label="2σ (largest axis)")
    top.plot(t, err, color="tab:blue", lw=1.3, label="‖x̂ − x‖")
    top.set_yscale("log")
    top.set_ylabel("target estimation error (m)")
    top.legend(loc="upper right")
    top.set_title(title or f"{h.env.scenario.name}: tracking")
    r_s = h.env.scenario.sensing.sweet_spot_radius_m
    colors = _robot_colors(h.robots)
    errors = metrics.sweet_spot_errors_m(h.positions_m[1:], h.target_m, r_s)
    for j in range(h.robots):
        bottom.plot(t, errors[:, j], color=colors[j], lw=1.2, label=f"robot {j}")
    share = metrics.CONVERGENCE_SHARE
    bottom.axhline(share * r_s, color="0.4", ls=":", lw=1, label=f"{100 * share:g} % of r_s (converged)")
    bottom.set_yscale("log")
    bottom.set_ylabel("| ‖q_j[k+1] − x[k]‖ − r_s | (m)")
    bottom.set_xlabel(TIME_AXIS)
    bottom.legend(loc="upper right", fontsize=7, ncol=2)
    return fig


def plot_margin(h: History, title: str | None = None) -> Figure:
    """The uplink margin γ̄_b(q_j[k]) − γ_t: left, per robot, its histogram over the second half of the run (the
    steps ``uplink_margin_db`` summarises) with the median and 5th percentile marked; right, along the trajectory,
    each robot's positions coloured by the margin there (the whole run), over the workspace and the safe disc."""
    s = h.env.scenario
    threshold = s.channel.base_threshold_db
    margin = h.uplink_mean_snr_db() - threshold  # (K, N), NaN where not alive
    summary_db = metrics.uplink_margin_db(margin + threshold, threshold)
    n = h.robots
    fig = Figure(figsize=(14, max(4.5, 1.6 * n + 1.0)), layout="constrained")
    left, right = fig.subfigures(1, 2, width_ratios=(1.0, 1.1))
    hist_axes = left.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    colors = _robot_colors(n)
    second = margin[h.steps // 2 :]
    known = margin[~np.isnan(margin)]
    lo, hi = (float(known.min()), float(known.max())) if known.size else (-1.0, 1.0)
    bins = np.linspace(min(lo, 0.0) - 0.5, hi + 0.5, 31)
    for j, ax in enumerate(hist_axes):
        values = second[:, j][~np.isnan(second[:, j])]
        ax.hist(values, bins=bins, color=colors[j], alpha=0.8)
        ax.axvline(0.0, color="black", lw=1, label="γ_t")
        med, p5 = summary_db["median"][j], summary_db["p5"][j]
        if med is not None and p5 is not None:
            ax.axvline(med, color="0.2", ls="--", lw=1, label=f"median {med:.1f} dB")
            ax.axvline(p5, color="0.2", ls=":", lw=1, label=f"p{metrics.MARGIN_PERCENTILE:g} {p5:.1f} dB")
        ax.set_ylabel(f"robot {j}\nsteps", rotation=0, ha="right", va="center")
        ax.legend(loc="upper left", fontsize=7)
    hist_axes[-1].set_xlabel("mean SNR − γ_t at the robot (dB), 2nd half of the run")
    hist_axes[0].set_title("uplink margin per robot")
    ax = right.subplots()
    draw_world(ax, h, "uplink margin along the trajectory")
    pts = h.positions_m[: h.steps].reshape(-1, 2)
    values = margin.reshape(-1)
    ok = ~np.isnan(values)
    if ok.any():
        span = max(abs(lo), abs(hi), 1.0)
        shown = ax.scatter(pts[ok, 0], pts[ok, 1], c=values[ok], s=9, cmap="RdYlGn", vmin=-span, vmax=span, zorder=6)
        right.colorbar(shown, ax=ax, shrink=0.85).set_label("mean SNR − γ_t (dB)")
    _zoom(ax, h)
    fig.suptitle(title or f"{s.name}: base link's mean-SNR margin over γ_t = {threshold:g} dB ({s.channel.multipath})")
    return fig


def comm_noise_by_snr(h: History, bin_db: float = 3.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The measured communication noise in SNR bins of ``bin_db``: bin centres (dB), the per-axis standard deviation
    of z_rx − z_sent in each (m) and how many measurements each holds; bins with fewer than 5 are left out."""
    snr, err = h.comm_noise_snr_db, h.comm_noise_error_m
    edges = np.arange(np.floor(snr.min() / bin_db) * bin_db, snr.max() + bin_db, bin_db)
    which = np.digitize(snr, edges) - 1
    centres, std, count = [], [], []
    for b in range(edges.size - 1):
        sel = which == b
        if sel.sum() >= 5:
            centres.append(edges[b] + bin_db / 2)
            std.append(float(np.sqrt(np.mean(err[sel] ** 2))))  # zero-mean noise: RMS per axis over both axes
            count.append(int(sel.sum()))
    return np.array(centres), np.array(std), np.array(count)


def plot_comm_noise(h: History, title: str | None = None) -> Figure:
    """Effective measurement noise against SNR (noise receiver): samples, binned σ and the law σ_c(γ) = √(c/γ)."""
    snr, err = h.comm_noise_snr_db, h.comm_noise_error_m
    receiver = h.env.channel.receiver
    fig, ax = subplots(figsize=(8, 5), constrained_layout=True)
    ax.scatter(snr, np.abs(err).ravel()[::2], s=4, color="tab:blue", alpha=0.25, label="|noise|, x axis")
    ax.scatter(snr, np.abs(err).ravel()[1::2], s=4, color="tab:orange", alpha=0.25, label="|noise|, y axis")
    centres, std, _ = comm_noise_by_snr(h)
    ax.plot(centres, std, "ko", label="measured σ per axis (3 dB bins)")
    grid = np.linspace(snr.min(), snr.max(), 200)
    ax.plot(grid, np.sqrt([receiver.noise_variance_m2(g) for g in grid]), "k-", lw=1.2, label="law σ_c(γ) = √(c/γ)")
    ax.set_yscale("log")
    ax.set_xlabel("received SNR (dB)")
    ax.set_ylabel("measurement noise added by the link (m)")
    ax.set_title(title or f"{h.env.scenario.name}: communication noise of the measurements that reached the base")
    ax.legend(loc="upper right", fontsize=8)
    return fig
