"""Plotting helpers shared by the study notebooks (Figs. 5-7 style; matplotlib only).

Nothing here computes a result of the paper: these functions draw what
:mod:`models` and :mod:`sim` computed, in one consistent style:

* objects as in the paper's Fig. 7 -- the red cylinder in a solid line, the
  yellow cube dashed (:data:`OBJECT_STYLE`);
* demonstration events (grasp, release, "this", "there") as thin vertical
  lines (:func:`mark_events`), the speech window ``W`` of Table III as a pair
  of dashed lines (:func:`mark_window`);
* Gaussians as their 1-sigma (or ``n_std``) ellipse (:func:`ellipse_points`);
* the cone of vision of Table II as rays on its surface (:func:`cone_rays`);
* success rates with their confidence intervals as points with error bars
  (:func:`plot_rates`).
"""
from __future__ import annotations

import numpy as np
from cuebench.models.common.checks import as_float_array, check_probability, check_spd
from cuebench.models.common.errors import CuebenchError

#: Line styles of the two objects (Fig. 7: red cylinder solid, yellow cube dashed).
OBJECT_STYLE = {
    "cylinder": dict(color="tab:red", ls="-"),
    "cube": dict(color="goldenrod", ls="--"),
}
#: Colours of the demonstration events.
EVENT_STYLE = {
    "grasp": dict(color="tab:green", ls="-"),
    "release": dict(color="tab:purple", ls="-"),
    "this": dict(color="tab:green", ls=":"),
    "there": dict(color="tab:purple", ls=":"),
}


def object_style(name: str) -> dict:
    """Matplotlib keyword arguments for object ``name`` (grey dotted for an unknown name)."""
    return dict(OBJECT_STYLE.get(name, dict(color="0.4", ls=":")))


def ellipse_points(mean, cov, n_std: float = 1.0, n: int = 200) -> np.ndarray:
    """Boundary of the ``n_std`` Mahalanobis ellipse of a 2-D Gaussian.

    Parameters
    ----------
    mean : ndarray of shape (2,)
    cov : ndarray of shape (2, 2), symmetric positive definite
    n_std : float
        Mahalanobis radius (> 0); 1 draws the ellipse ``x^T Sigma^-1 x = 1``.
    n : int
        Number of points (>= 3); the curve is closed (first point repeated last).

    Returns
    -------
    ndarray of shape (n, 2)
    """
    mu = as_float_array(mean, "mean", shape=(2,))
    cov = check_spd(as_float_array(cov, "cov", shape=(2, 2)), "cov")
    if not (np.isfinite(n_std) and n_std > 0):
        raise CuebenchError(f"n_std: must be a positive number, got {n_std}")
    if int(n) < 3:
        raise CuebenchError(f"n: need at least 3 points, got {n}")
    s = np.linspace(0.0, 2 * np.pi, int(n))
    circle = np.column_stack([np.cos(s), np.sin(s)])
    L = np.linalg.cholesky(cov)
    return mu + n_std * circle @ L.T


def cone_rays(direction, half_angle: float, n: int = 24) -> np.ndarray:
    """Unit directions of ``n`` rays on the surface of a cone of vision (Table II).

    Every ray makes the angle ``half_angle`` with ``direction``, so
    ``ray . d = cos(half_angle)``.

    Parameters
    ----------
    direction : ndarray of shape (3,)
        Cone axis (normalised here).
    half_angle : float
        Radians, in (0, pi/2).
    n : int
        Number of rays (>= 3), evenly spaced around the axis.

    Returns
    -------
    ndarray of shape (n, 3)
    """
    d = as_float_array(direction, "direction", shape=(3,))
    norm = np.linalg.norm(d)
    if norm < 1e-12:
        raise CuebenchError("direction: zero vector")
    d = d / norm
    theta = float(as_float_array(half_angle, "half_angle", ndim=0))
    if not 0.0 < theta < np.pi / 2:
        raise CuebenchError(f"half_angle: must lie in (0, pi/2) radians, got {theta:.6g}")
    if int(n) < 3:
        raise CuebenchError(f"n: need at least 3 rays, got {n}")
    helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    phi = np.linspace(0.0, 2 * np.pi, int(n), endpoint=False)[:, None]
    return np.cos(theta) * d + np.sin(theta) * (np.cos(phi) * e1 + np.sin(phi) * e2)


def ray_plane_hits(apex, rays, plane_origin, plane_axes) -> np.ndarray:
    """Plane coordinates ``(x1, x2)`` where rays from ``apex`` meet a plane (NaN if parallel or behind).

    Parameters
    ----------
    apex : ndarray of shape (3,)
    rays : ndarray of shape (n, 3)
    plane_origin : ndarray of shape (3,)
    plane_axes : ndarray of shape (2, 3), orthonormal rows

    Returns
    -------
    ndarray of shape (n, 2)
    """
    t1 = as_float_array(apex, "apex", shape=(3,))
    r = as_float_array(rays, "rays", shape=(None, 3))
    t2 = as_float_array(plane_origin, "plane_origin", shape=(3,))
    axes = as_float_array(plane_axes, "plane_axes", shape=(2, 3))
    normal = np.cross(axes[0], axes[1])
    den = r @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        s = ((t2 - t1) @ normal) / den
    s = np.where((np.abs(den) > 1e-12) & (s > 0), s, np.nan)
    hits = t1 + s[:, None] * r
    return (hits - t2) @ axes.T


def mark_events(ax, events: dict, names=("grasp", "release"), label: bool = True, **kwargs):
    """Thin vertical lines at the demonstration's event times.

    Parameters
    ----------
    ax : matplotlib Axes
    events : dict
        ``{"grasp": t, "release": t, ...}`` in seconds.
    names : sequence of str
        Which events to draw (those missing from ``events`` are skipped).
    label : bool
        Give the lines legend labels.
    kwargs
        Passed to ``ax.axvline`` (override the styles of :data:`EVENT_STYLE`).

    Returns
    -------
    list of Line2D
    """
    lines = []
    for name in names:
        if name not in events:
            continue
        style = dict(EVENT_STYLE.get(name, dict(color="0.5", ls="-")), lw=0.9, alpha=0.8)
        style.update(kwargs)
        lines.append(ax.axvline(float(events[name]), label=name if label else None, **style))
    return lines


def mark_window(ax, t_end: float, width: float, **kwargs):
    """The speech window ``[t_end - W, t_end]`` of Table III as two dashed vertical lines (Fig. 7).

    The window is cut at 0 (Table III: ``if t_j < W then W = t_j``). Returns the two Line2D.
    """
    if not (np.isfinite(width) and width > 0):
        raise CuebenchError(f"width: the window must be a positive number of seconds, got {width}")
    style = dict(color="0.35", ls="--", lw=0.9)
    style.update(kwargs)
    return [ax.axvline(max(0.0, float(t_end) - float(width)), **style), ax.axvline(float(t_end), **style)]


def plot_saliency(ax, t, p, names, ylabel: str = "$p^G$"):
    """Saliency of each object over time (Fig. 7, bottom row), one line per object.

    Parameters
    ----------
    ax : matplotlib Axes
    t : ndarray of shape (n,)
        Time (s).
    p : ndarray of shape (n, M)
        Saliency of each object, values in [0, 1].
    names : sequence of M str
        Object names (styles from :data:`OBJECT_STYLE`).
    """
    t = as_float_array(t, "t", ndim=1)
    p = check_probability(as_float_array(p, "p", shape=(t.size, None)), "p")
    if p.shape[1] != len(names):
        raise CuebenchError(f"names: {len(names)} names for {p.shape[1]} columns of p")
    lines = [ax.plot(t, p[:, k], lw=1.4, label=name, **object_style(name))[0] for k, name in enumerate(names)]
    ax.set_ylim(-0.05, 1.05)
    ax.set_ylabel(ylabel)
    return lines


def plot_rates(ax, labels, rates, ci, *, reference: float | None = None, reference_label: str = "",
               color="C0", horizontal: bool = True):
    """Success rates with confidence intervals as points with error bars.

    Parameters
    ----------
    ax : matplotlib Axes
    labels : sequence of n str
    rates : ndarray of shape (n,)
        Proportions in [0, 1].
    ci : ndarray of shape (n, 2)
        Lower and upper bounds, ``lo <= rate <= hi``.
    reference : float, optional
        A rate drawn as a vertical (or horizontal) dashed line, e.g. the baseline.
    horizontal : bool
        Conditions along the y axis (rates on x), read top to bottom.
    """
    rates = check_probability(as_float_array(rates, "rates", ndim=1), "rates")
    ci = check_probability(as_float_array(ci, "ci", shape=(rates.size, 2)), "ci")
    if len(labels) != rates.size:
        raise CuebenchError(f"labels: {len(labels)} labels for {rates.size} rates")
    if np.any(ci[:, 0] > rates + 1e-12) or np.any(ci[:, 1] < rates - 1e-12):
        raise CuebenchError("ci: every interval must contain its rate")
    pos = np.arange(rates.size)
    err = np.vstack([rates - ci[:, 0], ci[:, 1] - rates])
    if horizontal:
        art = ax.errorbar(rates, pos, xerr=err, fmt="o", color=color, capsize=3)
        ax.set_yticks(pos, labels)
        ax.set_ylim(rates.size - 0.5, -0.5)
        ax.set_xlim(-0.02, 1.02)
        ax.set_xlabel("success rate")
        if reference is not None:
            ax.axvline(reference, ls="--", color="0.5", lw=0.9, label=reference_label or None)
    else:
        art = ax.errorbar(pos, rates, yerr=err, fmt="o", color=color, capsize=3)
        ax.set_xticks(pos, labels)
        ax.set_ylim(-0.02, 1.02)
        ax.set_ylabel("success rate")
        if reference is not None:
            ax.axhline(reference, ls="--", color="0.5", lw=0.9, label=reference_label or None)
    ax.grid(alpha=0.3)
    return art
