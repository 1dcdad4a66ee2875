"""Figures of the learned skill in the paper's style (Figs. 2, 3 and 5; matplotlib only).

Draws what :mod:`cuebench.models.mixtures.skill` and :mod:`cuebench.sim.loop.reproduce` computed: demonstrations
and GMR envelopes relative to each object (mean +- ``n_std`` sd of one
coordinate over time), GMM components as ellipses in (time, coordinate), and a
top view of a situation with the fused path. Styles come from :mod:`cuebench.sim.workbench.plots`.
"""
from __future__ import annotations

import numpy as np
from cuebench.sim.workbench.plots import ellipse_points, mark_events, object_style
from cuebench.sim.world.situations import CUBE_SIZE, CYL_RADIUS
from matplotlib.patches import Circle, Polygon, Rectangle

AXIS = {"x": 0, "y": 1, "z": 2}


def envelope(ax, t, mean, cov, dim: str = "y", n_std: float = 1.0, color="tab:blue", label=None, alpha=0.25):
    """GMR mean of coordinate ``dim`` with a +-``n_std`` sd band; ``mean`` (T, 3), ``cov`` (T, 3, 3)."""
    i = AXIS[dim]
    m, sd = mean[:, i], np.sqrt(cov[:, i, i])
    ax.fill_between(t, m - n_std * sd, m + n_std * sd, color=color, alpha=alpha, lw=0)
    ax.plot(t, m, color=color, lw=1.8, label=label)


def demo_lines(ax, t, X, dim: str = "y", color="0.5", **kw):
    """Each demonstration's coordinate ``dim`` over time; ``X`` (demo, T, 3)."""
    for x in X:
        ax.plot(t, x[:, AXIS[dim]], color=color, lw=0.7, alpha=0.7, **kw)


def gmm_ellipses(ax, gmm, dim: str = "y", color="tab:orange", n_std: float = 1.0):
    """The GMM's components projected on (time, ``dim``) as 1-sd ellipses (data columns: t, x, y, z)."""
    j = 1 + AXIS[dim]
    for mu, c in zip(gmm.means_, gmm.covariances_):
        sub = c[np.ix_([0, j], [0, j])]
        pts = ellipse_points(mu[[0, j]], sub, n_std=n_std)
        ax.add_patch(Polygon(pts, closed=True, fc=color, ec=color, alpha=0.3, lw=1))


def frame_panel(ax, t, X, gen_mean, gen_cov, dim, obj, events=None, title=None):
    """One panel of Fig. 2/5: demonstrations relative to ``obj`` and the GMR envelope."""
    demo_lines(ax, t, X, dim)
    envelope(ax, t, gen_mean, gen_cov, dim, color=object_style(obj)["color"], label="GMR +- 1 sd")
    if events:
        mark_events(ax, events, label=False)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"${dim}^{{({obj})}}$ (m)")
    if title:
        ax.set_title(title)


def top_view(ax, situation, paths=(), labels=(), title=None, table_half=(0.12, 0.22), centre=(0.13, -0.05)):
    """Top view (x forward, y left) of a situation with hand paths (each (T, 3))."""
    ax.add_patch(Rectangle((centre[0] - table_half[0], centre[1] - table_half[1]), 2 * table_half[0],
                           2 * table_half[1], fc="0.93", ec="0.7", zorder=0))

    ax.add_patch(Circle(situation.cylinder[:2], CYL_RADIUS, fc="tab:red", ec="k", zorder=3, label="cylinder"))
    h = CUBE_SIZE / 2
    c, s = np.cos(situation.cube_yaw), np.sin(situation.cube_yaw)
    corners = situation.cube[:2] + np.array([[-h, -h], [h, -h], [h, h], [-h, h]]) @ np.array([[c, s], [-s, c]])
    ax.add_patch(Polygon(corners, closed=True, fc="gold", ec="k", zorder=3, label="cube"))
    for p, lab in zip(paths, labels or [None] * len(paths)):
        ax.plot(p[:, 0], p[:, 1], lw=1.5, label=lab, zorder=4)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, forward)")
    ax.set_ylabel("y (m, left)")
    ax.set_xlim(centre[0] - table_half[0], centre[0] + table_half[0])
    ax.set_ylim(centre[1] - table_half[1], centre[1] + table_half[1])
    if title:
        ax.set_title(title)


def sd_profile(cov) -> np.ndarray:
    """Envelope size over time: sqrt of the mean of the coordinate variances, (..., T)."""
    cov = np.asarray(cov, float)
    return np.sqrt(np.trace(cov, axis1=-2, axis2=-1) / cov.shape[-1])
