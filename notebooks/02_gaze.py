# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Gaze saliency: the cone of vision and its ellipse on the table (Fig. 6, Table II, Eq. 1)
#
# **Question.** The paper turns the teacher's head orientation into a probability that the
# robot's attention should go to each object on the table: the *cone of vision* from the head is
# cut by the table plane, the cut (an ellipse) is read as a 2-D Gaussian, and each object's
# initial position $x^{(i)}$ gets a likelihood under it; normalising over objects gives the
# saliency $p^G_{i,j}$ of Eq. 1. Does this give a clean, usable cue over a whole demonstration,
# and what happens at the steps where the cut is not an ellipse?
#
# **Data.** One observational demonstration of the stacking task by the simulated teacher
# (`cuebench.sim.teacher.demonstrator`): the head pose comes through the simulated orientation sensors, the object
# positions through the robot's (simulated) vision, as in the paper. Then a set of expert
# demonstrations for statistics.
#
# **Model.** `cuebench.models.cues.gaze` (Table II step by step, vectorized over time steps) and
# `cuebench.sim.teacher.cues` (the same applied to a demonstration set).

# %%
# needs: none  (derived data in data/processed this study reads; the report builds it first)
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from cuebench.models.cues import gaze
from cuebench.sim.teacher.cues import DEFAULT_HALF_ANGLE, annotate
from cuebench.sim.teacher.demonstrator import Teacher
from cuebench.sim.workbench import plots, studies
from cuebench.sim.world.situations import CUBE_SIZE, CYL_RADIUS, TABLE_Z
from IPython.display import Markdown, display
from matplotlib.patches import Circle, Polygon

studies.start("02_gaze")
SEED = studies.seed(3, name="teacher")
SET_SEED = studies.seed(11, name="teacher_set")
theta = DEFAULT_HALF_ANGLE               # half angle of the cone of vision (rad)
plane_origin, plane_axes = gaze.table_plane(TABLE_Z)
NAMES = ("cylinder", "cube")

teacher = Teacher("expert", seed=SEED)
situation = teacher.situations(1)[0]
rec = teacher.demonstrate(situation)
head, look = rec.traces["head_position"], rec.traces["head_direction"]
objects = np.stack([rec.objects[k][0] for k in NAMES])      # (M, 3) initial positions seen by the robot
ev = rec.events
print(f"one demonstration: {rec.t.size} steps at {1 / np.diff(rec.t).mean():.0f} Hz, {rec.t[-1]:.2f} s; "
      f"grasp at {ev['grasp']:.2f} s, release at {ev['release']:.2f} s")
print(f"cone half angle {np.degrees(theta):.1f} deg; table plane z = {TABLE_Z} m; "
      f"head {head[0, 2] - TABLE_Z:.3f} m above the table")

# %% [markdown]
# ## Table II, step by step, at one time step
#
# We take the step 0.3 s before the grasp, while the teacher looks at the cylinder, and follow
# Table II literally (forming $M$ and the $3\times3$ conic matrix $C$, which `cuebench.models.cues.gaze` avoids
# for speed), then compare with `cuebench.models.cues.gaze.gaze_ellipse`.
#
# The cone with vertex $t_1$, direction $d_1$ and half angle $\theta$ is
# $(x-t_1)^T M (x-t_1)=0$ with $M = d_1 d_1^T - \cos^2\theta\, I$; the table is
# $x = t_2 + x_1 d_{21} + x_2 d_{22}$.

# %%
j0 = int(np.searchsorted(rec.t, ev["grasp"] - 0.3))
t1, d1 = head[j0], look[j0] / np.linalg.norm(look[j0])
t2, (d21, d22) = plane_origin, plane_axes
M = np.outer(d1, d1) - np.cos(theta) ** 2 * np.eye(3)
t12 = t2 - t1
c1, c2, c3 = d21 @ M @ d21, d21 @ M @ d22, d22 @ M @ d22
c4, c5, c6 = t12 @ M @ d21, t12 @ M @ d22, t12 @ M @ t12
C = np.array([[c1, c2, c4], [c2, c3, c5], [c4, c5, c6]])
display(pd.DataFrame({"coefficient": ["c1", "c2", "c3", "c4", "c5", "c6"],
                      "value": [c1, c2, c3, c4, c5, c6]}).set_index("coefficient").T)
print(f"step t_j = {rec.t[j0]:.2f} s; apex t1 = {np.round(t1, 4)} m, direction d1 = {np.round(d1, 4)}")

# %% [markdown]
# The canonical form: diagonalise $C_R = R \Lambda R^T$ (PCA), translate by
# $t = -R\Lambda^{-1}R^T C_t$; then $C_c = H^T C H$, with $H$ the Euclidean transformation of
# rotation $R$ and translation $t$, must be diagonal. The semi-axes are $a = \sqrt{-C_{c3}/C_{c1}}$, $b = \sqrt{-C_{c3}/C_{c2}}$ and
# the Gaussian is $\mathcal{N}(t, R\,\mathrm{diag}(a^2, b^2)\,R^T)$.

# %%
C_R, C_t = C[:2, :2], C[:2, 2]
lam, R = np.linalg.eigh(C_R)
t_c = -R @ np.diag(1 / lam) @ R.T @ C_t
H = np.block([[R, t_c[:, None]], [np.zeros((1, 2)), np.ones((1, 1))]])
Cc = H.T @ C @ H
a, b = np.sqrt(-Cc[2, 2] / Cc[0, 0]), np.sqrt(-Cc[2, 2] / Cc[1, 1])
Sigma = R @ np.diag([a ** 2, b ** 2]) @ R.T
mean_lib, cov_lib = gaze.gaze_ellipse(t1, d1, theta, plane_origin, plane_axes)
off_diag = np.abs(Cc - np.diag(np.diag(Cc))).max()
print(f"eigenvalues of C_R: {lam}; largest |off-diagonal| of H^T C H: {off_diag:.2e}")
print(f"canonical conic: Cc1 = {Cc[0, 0]:.5f}, Cc2 = {Cc[1, 1]:.5f}, Cc3 = {Cc[2, 2]:.3e}")
print(f"semi-axes a = {1e3 * a:.1f} mm, b = {1e3 * b:.1f} mm; centre t = {np.round(t_c, 4)} m (plane coordinates)")
err_mean = np.abs(mean_lib - t_c).max()
err_cov = np.abs(cov_lib - Sigma).max()
print(f"cuebench.models.cues.gaze.gaze_ellipse vs this derivation: |mean diff| {err_mean:.1e} m, |cov diff| {err_cov:.1e} m^2")
assert err_mean < 1e-12 and err_cov < 1e-12

# %% [markdown]
# **Check against geometry.** Rays on the cone's surface (angle $\theta$ to the axis) must hit the
# table exactly on the ellipse, i.e. at Mahalanobis distance 1 from the Gaussian's mean. Note also
# that the mean is the ellipse's centre, *not* the point where the gaze axis meets the table: for
# an oblique cut the centre lies farther along the line of sight.

# %%
rays = plots.cone_rays(d1, theta, n=72)
hits = plots.ray_plane_hits(t1, rays, plane_origin, plane_axes)
maha = np.sqrt(np.einsum("ni,ij,nj->n", hits - t_c, np.linalg.inv(Sigma), hits - t_c))
axis_hit = plots.ray_plane_hits(t1, d1[None], plane_origin, plane_axes)[0]
ray_err = np.abs(maha - 1).max()
centre_shift = np.linalg.norm(axis_hit - t_c)
print(f"72 surface rays: Mahalanobis distance of their hits = 1 within {ray_err:.1e}")
print(f"gaze-axis hit to ellipse centre: {1e3 * centre_shift:.2f} mm")
studies.headline("cone_ray_check", ray_err, ".1e",
                 description="max |Mahalanobis - 1| of cone-surface rays hitting the table (Table II ellipse)");

# %% [markdown]
# ## Fig. 6: the cone, its ellipse, the Gaussian, the saliency
#
# Saliencies over the whole demonstration (Eq. 1, in log space, all steps at once), with the
# per-step flag of the cut.

# %%
p, flags = gaze.saliency(head, look, theta, plane_origin, plane_axes, objects, return_flags=True)
means, covs, _ = gaze.gaze_ellipses(head, look, theta, plane_origin, plane_axes)
xy_obj = (objects - plane_origin) @ plane_axes.T

fig = plt.figure(figsize=(13, 11.5))
gs = fig.add_gridspec(2, 2, height_ratios=[1.3, 1], hspace=0.28, wspace=0.25,
                      left=0.06, right=0.97, top=0.96, bottom=0.05)
ax3 = fig.add_subplot(gs[0, :], projection="3d")
# table patch around the head's foot and the objects
lo = np.minimum(xy_obj.min(0), t1[:2]) - 0.04
hi = np.maximum(xy_obj.max(0), t1[:2]) + 0.04
tx, ty = np.meshgrid([lo[0], hi[0]], [lo[1], hi[1]])
ax3.plot_surface(tx, ty, np.full_like(tx, TABLE_Z), color="burlywood", alpha=0.25)
for r in rays[::3]:   # cone surface rays from the head to the table
    s = (TABLE_Z - t1[2]) / r[2]
    seg = np.vstack([t1, t1 + s * r])
    ax3.plot(seg[:, 0], seg[:, 1], seg[:, 2], color="tab:blue", lw=0.5, alpha=0.6)
s_ax = (TABLE_Z - t1[2]) / d1[2]
ax3.plot(*np.vstack([t1, t1 + s_ax * d1]).T, color="tab:blue", lw=1.5, label="gaze axis $d_1$")
ell = plots.ellipse_points(t_c, Sigma)
ax3.plot(ell[:, 0], ell[:, 1], np.full(len(ell), TABLE_Z), color="k", lw=1.5, label="cut: ellipse")
ax3.scatter(*t1, color="tab:blue", s=40, label="head (apex $t_1$)")
for name, pos in zip(NAMES, objects):
    ax3.scatter(pos[0], pos[1], TABLE_Z, s=90, color=plots.object_style(name)["color"], label=name,
                depthshade=False)
ax3.plot(means[:, 0], means[:, 1], np.full(len(means), TABLE_Z), color="0.4", lw=0.6,
         label="ellipse centre over the demonstration")
ax3.set_xlabel("x (m)")
ax3.set_ylabel("y (m)")
ax3.set_zlabel("z (m)")
ax3.set_title(f"Cone of vision (half angle {np.degrees(theta):.0f}°) at t = {rec.t[j0]:.2f} s cut by the table")
ax3.set_xlim(lo[0], hi[0])
ax3.set_ylim(lo[1], hi[1])
ax3.set_zlim(TABLE_Z, t1[2] + 0.01)
ax3.set_box_aspect((hi[0] - lo[0], hi[1] - lo[1], t1[2] + 0.01 - TABLE_Z), zoom=1.1)
ax3.view_init(elev=22, azim=-120)
ax3.legend(loc="upper left", bbox_to_anchor=(1.0, 0.9), fontsize=9)

# bottom-left: the Gaussian in plane coordinates, zoomed on the objects
ax = fig.add_subplot(gs[1, 0])
zlo = np.minimum(xy_obj.min(0), ell.min(0)) - 0.03   # zoom: objects and the ellipse
zhi = np.maximum(xy_obj.max(0), ell.max(0)) + 0.03
gx, gy = np.meshgrid(np.linspace(zlo[0], zhi[0], 300), np.linspace(zlo[1], zhi[1], 300))
pts = np.stack([gx, gy], -1) - t_c
dens = np.exp(-0.5 * np.einsum("...i,ij,...j->...", pts, np.linalg.inv(Sigma), pts)) \
    / (2 * np.pi * np.sqrt(np.linalg.det(Sigma)))
cf = ax.contourf(gx, gy, dens, levels=12, cmap="Blues")
fig.colorbar(cf, ax=ax, label="density (1/m²)")
ax.plot(ell[:, 0], ell[:, 1], "k", lw=1.2, label="ellipse (1σ)")
for name, (x, y), (_, yaw) in zip(NAMES, xy_obj, (rec.objects[k] for k in NAMES)):
    col = plots.object_style(name)["color"]
    if name == "cylinder":
        ax.add_patch(Circle((x, y), CYL_RADIUS, fc=col, ec="k", alpha=0.8))
    else:
        h = CUBE_SIZE / 2
        corners = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
        rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        ax.add_patch(Polygon(corners @ rot.T + [x, y], fc=col, ec="k", alpha=0.8))
    ax.plot(x, y, "k+", ms=8)
    ax.annotate(f"$x^{{({name})}}$", (x, y), xytext=(6, 6), textcoords="offset points")
ax.plot(*axis_hit, "x", color="tab:blue", ms=8, label="gaze axis hit")
ax.set_xlim(zlo[0], zhi[0])
ax.set_ylim(zlo[1], zhi[1])
ax.set_aspect("equal")
ax.set_xlabel("$x_1$ on the table (m)")
ax.set_ylabel("$x_2$ on the table (m)")
ax.set_title(f"2-D Gaussian $\\mathcal{{N}}(t, R\\Sigma_cR^T)$ at t = {rec.t[j0]:.2f} s")
ax.legend(loc="lower right", fontsize=8)

# bottom-right: saliency over the demonstration, flags underneath
ax = fig.add_subplot(gs[1, 1])
plots.plot_saliency(ax, rec.t, p, NAMES)
plots.mark_events(ax, ev)
ax.axvline(rec.t[j0], color="tab:blue", lw=0.8, ls=":", label="step of the panels")
bad = flags != gaze.ELLIPSE
ax.fill_between(rec.t, -0.05, 1.05, where=bad, color="0.8", step="mid", label="flagged (not an ellipse)")
ax.set_xlabel("t (s)")
ax.set_title("Saliency $p^G_{i,j}$ of each object (Eq. 1)")
ax.legend(loc="center right", fontsize=8)
studies.savefig(fig, "fig6_gaze")
plt.show()

# %% [markdown]
# ## Headline numbers of this demonstration
#
# "Near the grasp" is the 0.5 s before the grasp (the teacher looks at the cylinder), "near the
# release" the 0.5 s before the release (the cube).

# %%
def window_mean(t, values, t_event, width=0.5):
    sel = (t > t_event - width) & (t <= t_event)
    return float(values[sel].mean())


pg_grasp = window_mean(rec.t, p[:, 0], ev["grasp"])
pg_release = window_mean(rec.t, p[:, 1], ev["release"])
flagged = float(np.mean(flags != gaze.ELLIPSE))
print(f"mean p^G(cylinder) in the 0.5 s before the grasp: {pg_grasp:.3f}")
print(f"mean p^G(cube) in the 0.5 s before the release:   {pg_release:.3f}")
print(f"flagged steps: {flagged:.1%} ({np.bincount(flags, minlength=5).tolist()} per flag {gaze.FLAG_NAMES})")
studies.headline("pG_cylinder_before_grasp", pg_grasp, ".3f",
                 description=f"mean saliency of the cylinder, 0.5 s before the grasp (one demo, {np.degrees(theta):.0f}° cone)")
studies.headline("pG_cube_before_release", pg_release, ".3f",
                 description=f"mean saliency of the cube, 0.5 s before the release (one demo, {np.degrees(theta):.0f}° cone)");

# %% [markdown]
# ## Over a set of demonstrations, and the choice of the half angle
#
# The paper gives no half angle. We apply the same rule to a set of expert demonstrations
# (`cuebench.sim.teacher.cues.annotate`, gaze only) for several half angles: a wider cone gives a wider Gaussian,
# and the saliency of the attended object falls towards the uniform 1/2.

# %%
n_set = 10
ds = Teacher("expert", seed=SET_SEED).demo_set(n_set)
rows = []
for deg in sorted({2.5, 5.0, 10.0, 20.0, 30.0, float(np.degrees(theta))}):
    a_ds = annotate(ds, speech=False, half_angle=np.radians(deg), seed=SET_SEED)
    pg = a_ds["p_gaze"]
    t = a_ds["time"].values
    g = np.mean([window_mean(t, pg.sel(object="cylinder").values[k], a_ds["grasp_time"].values[k])
                 for k in range(n_set)])
    r = np.mean([window_mean(t, pg.sel(object="cube").values[k], a_ds["release_time"].values[k])
                 for k in range(n_set)])
    rows.append({"half angle (deg)": deg, "p^G cylinder before grasp": g, "p^G cube before release": r,
                 "flagged steps": float((a_ds["gaze_flag"].values != gaze.ELLIPSE).mean())})
table = pd.DataFrame(rows).set_index("half angle (deg)")
display(table.style.format("{:.3f}"))

fig, ax = plt.subplots(figsize=(6.5, 3.8))
ax.plot(table.index, table["p^G cylinder before grasp"], "o-", color=plots.object_style("cylinder")["color"],
        label="cylinder, 0.5 s before grasp")
ax.plot(table.index, table["p^G cube before release"], "s--", color=plots.object_style("cube")["color"],
        label="cube, 0.5 s before release")
ax.axhline(0.5, color="0.5", lw=0.8, ls=":", label="uniform (no information)")
ax.axvline(np.degrees(theta), color="tab:blue", lw=0.8, ls="--", label="default (cuebench.sim.teacher.cues)")
ax.set_xlabel("half angle θ of the cone of vision (deg)")
ax.set_ylabel("mean saliency of the attended object")
ax.set_ylim(0.4, 1.02)
ax.set_title(f"Saliency of the attended object vs cone width ({n_set} expert demonstrations)")
ax.legend(fontsize=8)
ax.grid(alpha=0.3)
fig.tight_layout()
plt.show()

row = table.loc[np.degrees(theta)]
studies.headline("pG_set_grasp", row["p^G cylinder before grasp"], ".3f",
                 description=f"mean cylinder saliency before grasp over {n_set} expert demos, {np.degrees(theta):.0f}° cone")
studies.headline("pG_set_release", row["p^G cube before release"], ".3f",
                 description=f"mean cube saliency before release over {n_set} expert demos, {np.degrees(theta):.0f}° cone")
studies.headline("flagged_fraction", row["flagged steps"], ".1%",
                 description=f"fraction of steps whose cut is not an ellipse ({n_set} expert demos)");

# %% [markdown]
# ## Beyond the paper: when the cut is not an ellipse
#
# Table II treats only the elliptical cut. Tilting the gaze up from the table (same head, same
# azimuth), the cut grows, becomes a parabola when the axis makes the half angle with the table,
# a hyperbola beyond, and finally the forward cone misses the table (the "ellipse" then belongs
# to the backward nappe). `cuebench.models.cues.gaze` flags these steps and, by its stated rule, gives them the
# uniform saliency $1/M$ (or 0 with `on_degenerate="zero"`): no NaN, no exception.

# %%
elev = np.radians(np.linspace(-80, 40, 2401))   # angle of the gaze below (<0) / above (>0) the horizon
az = np.arctan2(look[j0, 1], look[j0, 0])
dirs = np.column_stack([np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az), np.sin(elev)])
apex = np.broadcast_to(t1, dirs.shape)
m_s, c_s, f_s = gaze.gaze_ellipses(apex, dirs, theta, plane_origin, plane_axes)
p_s = gaze.saliency(apex, dirs, theta, plane_origin, plane_axes, objects)
p_zero = gaze.saliency(apex, dirs, theta, plane_origin, plane_axes, objects, on_degenerate="zero")
ev_s = np.linalg.eigvalsh(c_s)
semi = np.sqrt(np.clip(ev_s, 0, None))
assert np.isfinite(p_s).all() and np.isfinite(p_zero).all()

fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
deg = np.degrees(elev)
ok = f_s == gaze.ELLIPSE
axs[0].semilogy(deg[ok], semi[ok, 1], label="major semi-axis a")
axs[0].semilogy(deg[ok], semi[ok, 0], label="minor semi-axis b")
axs[0].set_ylabel("semi-axis (m)")
axs[0].set_title("Cut of the cone by the table as the gaze tilts up")
plots.plot_saliency(axs[1], deg, p_s, NAMES, ylabel="$p^G$ (uniform rule)")
axs[1].plot(deg, p_zero[:, 0], color="k", lw=0.8, ls=":", label='cylinder, on_degenerate="zero"')
colors = {gaze.PARABOLA: "tab:orange", gaze.HYPERBOLA: "tab:red", gaze.BEHIND: "0.6",
          gaze.APEX_ON_PLANE: "k"}
for a_ in axs:
    for flag, col in colors.items():
        sel = f_s == flag
        if sel.any():
            a_.fill_between(deg, 0, 1, where=sel, transform=a_.get_xaxis_transform(), color=col, alpha=0.2,
                            step="mid", label=gaze.FLAG_NAMES[flag] if a_ is axs[0] else None)
axs[0].legend(fontsize=8, loc="upper left")
axs[1].legend(fontsize=8, loc="center left")
axs[1].set_xlabel("gaze elevation above the horizon (deg)")
fig.tight_layout()
plt.show()

first = {gaze.FLAG_NAMES[f]: float(deg[np.argmax(f_s == f)]) for f in np.unique(f_s)}
print("first elevation (deg) at which each flag appears:", {k: round(v, 2) for k, v in first.items()})
print(f"expected from the geometry: parabola at -{np.degrees(theta):.1f} deg (the axis makes the half angle "
      f"with the table), hyperbola up to +{np.degrees(theta):.1f} deg, then only the backward nappe cuts the table")

# %% [markdown]
# ## Conclusion

# %%
display(Markdown(
    f"- Table II followed literally and `cuebench.models.cues.gaze.gaze_ellipse` agree to {max(err_mean, err_cov):.0e}; rays on "
    f"the cone's surface hit the table on the ellipse within {ray_err:.0e} in Mahalanobis distance.\n"
    f"- The Gaussian's mean is the ellipse centre, {1e3 * centre_shift:.1f} mm beyond the gaze-axis hit at the "
    f"step shown.\n"
    f"- With a {np.degrees(theta):.0f}° cone the attended object dominates: mean saliency {pg_grasp:.2f} for the "
    f"cylinder before the grasp and {pg_release:.2f} for the cube before the release in this demonstration, "
    f"{row['p^G cylinder before grasp']:.2f} and {row['p^G cube before release']:.2f} over {n_set} demonstrations; "
    f"at 20° these fall to {table.loc[20.0, 'p^G cylinder before grasp']:.2f} and "
    f"{table.loc[20.0, 'p^G cube before release']:.2f}: the half angle, which the paper does not give, sets how "
    f"sharp the cue is.\n"
    f"- {row['flagged steps']:.1%} of the steps of the {n_set} demonstrations are flagged "
    + ("(the simulated teacher always looks down at the table), so the flag rule is exercised by the sweep: "
       if row["flagged steps"] == 0 else "; in the sweep ")
    + "as the gaze tilts up the ellipse grows without bound before the parabola, and the uniform saliency "
    "is the limit the ellipse's saliencies approach."))

# %%
studies.verdict(
    question="Does the gaze cone's cut of the table (Eq. 1, Table II) single out the object the teacher attends to?",
    sentence=(f"With a {np.degrees(theta):.0f}° cone the attended object dominates: mean saliency "
              f"{row['p^G cylinder before grasp']:.2f} for the cylinder before the grasp and "
              f"{row['p^G cube before release']:.2f} for the cube before the release over {n_set} expert "
              f"demonstrations; at 20° these fall to {table.loc[20.0, 'p^G cylinder before grasp']:.2f} and "
              f"{table.loc[20.0, 'p^G cube before release']:.2f}."),
    key_figure="fig6_gaze",
    key_numbers=["pG_set_grasp", "pG_set_release", "flagged_fraction"])
