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
# # Encoding and generalization in the frames of the objects (Fig. 2, Table I)
#
# **Question.** From a few demonstrations of the stacking task given by an *expert* teacher (who
# moves the objects progressively between demonstrations), does the GMM/GMR model find where the
# task is constrained — the hand relative to the cylinder when grasping, relative to the cube when
# dropping — and does the fused controller reproduce the skill in a situation it has never seen?
# The paper's Fig. 2 shows the model after 1, 3 and 6 demonstrations.
#
# **Data.** Observational demonstrations by the simulated teacher (`cuebench.sim.teacher.demonstrator`): orientation
# sensors on torso and arm, converted to joint angles and through the HOAP-3 forward kinematics to
# the hand path, rescaled to $T$ = 200 steps over 8 s (Table I).
#
# **Model.** In each object's frame, a GMM on $(t, x^{(n)})$ with $K$ chosen by BIC; GMR gives
# $\hat{x}^{(n)}_t, \hat{\Sigma}^{(n)}_t$ with the paper's covariance $\sum_k \beta_k^2 \hat\Sigma_k$;
# the model is updated incrementally after each demonstration (generative method, $K$ re-chosen by
# BIC, no demonstration kept); for a new situation the frames are mapped to the world and fused by
# the product of Gaussians.

# %%
# needs: none  (derived data in data/processed this study reads; the report builds it first)
import copy

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from cuebench.models.common.data import select_demos
from cuebench.models.mixtures.skill import SkillModel, frame_data
from cuebench.sim.loop.reproduce import CHANNELS, execute, plan, with_elevation
from cuebench.sim.teacher.sessions import new_situations, session_demos
from cuebench.sim.workbench import skillplots, studies
from cuebench.sim.world.stacking import StackingWorld
from IPython.display import display

studies.start("01_encoding")
SEED = studies.seed(0, name="session")
demos = with_elevation(session_demos("expert", 6, SEED, cues=False))
t = demos["time"].values
events = {"grasp": float(demos["grasp_time"].mean()), "release": float(demos["release_time"].mean())}
print(f"{demos.sizes['demo']} demonstrations, {t.size} steps over {t[-1]:.0f} s; "
      f"mean grasp at {events['grasp']:.2f} s, release at {events['release']:.2f} s")

# %% [markdown]
# ## The demonstrations
# The expert moves both objects between demonstrations; the hand paths (top view) start and end
# anywhere near the body but always pass through the cylinder and over the cube.

# %%
from cuebench.sim.world.situations import Situation

fig, axes = plt.subplots(1, 3, figsize=(12, 4.2), sharey=True)
for ax, d in zip(axes, (0, 2, 5)):
    one = demos.isel(demo=d)
    sit = Situation(one["position_cylinder"].values, float(one["yaw_cylinder"]), one["position_cube"].values,
                    float(one["yaw_cube"]))
    skillplots.top_view(ax, sit, [one["hand"].values], ["hand path"], title=f"demonstration {d + 1}")
axes[0].legend(loc="lower left", fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# ## The model after 1, 3 and 6 demonstrations (Fig. 2)
# Rows: the hand's lateral coordinate $y$ relative to the cylinder and to the cube. Grey: the
# demonstrations seen so far, in that object's frame; coloured: the GMR mean and $\pm 1$ sd envelope.

# %%
model = SkillModel(channels=CHANNELS, random_state=SEED)
snapshots = {}
for n in range(1, 7):
    if n == 1:
        model.fit(select_demos(demos, [0]), min_demos=1)
    else:
        model.update(select_demos(demos, [n - 1]))
    if n in (1, 3, 6):
        m, c = model.local()
        snapshots[n] = dict(mean=m, cov=c, K={o: g.n_components_ for o, g in model.frame_gmms_.items()},
                            bic={o: dict(g.bic_) for o, g in model.frame_gmms_.items()},
                            model=copy.deepcopy(model))

fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
for col, n in enumerate((1, 3, 6)):
    for row, obj in enumerate(model.objects_):
        X = frame_data(select_demos(demos, range(n)), obj)
        skillplots.frame_panel(axes[row, col], t, X, snapshots[n]["mean"][row], snapshots[n]["cov"][row], "y", obj,
                               events, title=f"{obj} frame, {n} demo{'s' if n > 1 else ''} (K = {snapshots[n]['K'][obj]})")
for ax in axes[0]:
    ax.set_xlabel("")
plt.tight_layout()
plt.show()

# %% [markdown]
# The envelope size $\sqrt{\mathrm{tr}\,\hat\Sigma_t / 3}$ over time measures where each frame
# constrains the task: after 6 demonstrations it should be thin for the cylinder at the grasp and
# for the cube at the release.

# %%
i_grasp = int(np.argmin(abs(t - events["grasp"])))
i_drop = int(np.argmin(abs(t - events["release"])))
rows = []
fig, ax = plt.subplots(figsize=(9, 3.5))
for n, ls in zip((1, 3, 6), (":", "--", "-")):
    sd = skillplots.sd_profile(snapshots[n]["cov"])
    for j, obj in enumerate(model.objects_):
        ax.plot(t, 1000 * sd[j], ls=ls, color=skillplots.object_style(obj)["color"], label=f"{obj}, {n} demo{'s' if n > 1 else ''}")
        rows.append({"demos": n, "frame": obj, "sd at grasp (mm)": 1000 * sd[j, i_grasp],
                     "sd at release (mm)": 1000 * sd[j, i_drop], "median sd (mm)": 1000 * np.median(sd[j])})
ax.set_yscale("log")
ax.set_xlabel("t (s)")
ax.set_ylabel("envelope sd (mm)")
ax.axvline(events["grasp"], color="tab:green", lw=0.8)
ax.axvline(events["release"], color="tab:purple", lw=0.8)
ax.legend(ncol=3, fontsize=8)
ax.set_title("GMR envelope size per frame (vertical lines: mean grasp and release)")
plt.tight_layout()
plt.show()
table = pd.DataFrame(rows).round(2)
display(table)
last = table[table.demos == 6].set_index("frame")
studies.headline("sd_cylinder_at_grasp_6", last.loc["cylinder", "sd at grasp (mm)"], fmt=".1f", unit="mm",
                 description="cylinder-frame envelope sd at the grasp after 6 expert demos")
studies.headline("sd_cube_at_grasp_6", last.loc["cube", "sd at grasp (mm)"], fmt=".1f", unit="mm",
                 description="cube-frame envelope sd at the grasp after 6 expert demos")
studies.headline("sd_cube_at_release_6", last.loc["cube", "sd at release (mm)"], fmt=".1f", unit="mm",
                 description="cube-frame envelope sd at the release after 6 expert demos")

# %% [markdown]
# ## BIC over the number of components (6 demonstrations)

# %%
fig, ax = plt.subplots(figsize=(6, 3.5))
for obj in model.objects_:
    b = snapshots[6]["bic"][obj]
    ks = sorted(b)
    ax.plot(ks, [b[k] for k in ks], marker="o", label=f"{obj} frame", color=skillplots.object_style(obj)["color"])
    ax.plot(snapshots[6]["K"][obj], b[snapshots[6]["K"][obj]], "k*", ms=12)
ax.set_xlabel("K (components)")
ax.set_ylabel("BIC")
ax.legend()
ax.set_title("BIC of the last refit; star: K chosen")
plt.tight_layout()
plt.show()
studies.headline("K_cylinder_6", snapshots[6]["K"]["cylinder"], fmt="d", description="K by BIC, cylinder frame, 6 demos")

# %% [markdown]
# ## Reproduction in a new situation after 1, 3 and 6 demonstrations (Fig. 2, last row)

# %%
sit = new_situations(1, SEED + 100)[0]
fig, axes = plt.subplots(1, 3, figsize=(13, 4.3), sharey=True)
outcomes = {}
for ax, n in zip(axes, (1, 3, 6)):
    p = plan(snapshots[n]["model"], sit)
    with StackingWorld() as world:
        out, reason = execute(p, sit, world)
    outcomes[n] = out.success
    skillplots.top_view(ax, sit, [p.generalization.mean], ["fused path"],
                        title=f"{n} demo{'s' if n > 1 else ''}: {'stacked' if out.success else reason}")
axes[0].legend(loc="lower left", fontsize=8)
plt.tight_layout()
plt.show()
studies.headline("new_situation_success_after_6", int(outcomes[6]), fmt="d",
                 description="the shown new situation stacked after 6 demos (1 = yes)")

# %% [markdown]
# **Conclusion.** After a single demonstration the envelopes only reflect the GMM's temporal
# smoothing; with more demonstrations in varied situations, the cylinder frame becomes thin around
# the grasp and the cube frame around the release (table above), which is what lets the product of
# Gaussians follow the right object at the right time in a new situation. Success rates over many
# situations and the learning curve are in study 06.

# %%
studies.verdict(
    question="Does GMM/GMR find where each object's frame constrains the task as demonstrations accumulate?",
    sentence=(f"After 6 expert demonstrations the cylinder frame's envelope is "
              f"{last.loc['cylinder', 'sd at grasp (mm)']:.1f} mm at the grasp and the cube frame's "
              f"{last.loc['cube', 'sd at release (mm)']:.1f} mm at the release (against "
              f"{last.loc['cube', 'sd at grasp (mm)']:.1f} mm for the cube at the grasp); the shown new situation "
              f"was {'stacked' if outcomes[6] else 'not stacked'}."),
    key_figure=fig,
    key_numbers=["sd_cylinder_at_grasp_6", "sd_cube_at_release_6", "sd_cube_at_grasp_6",
                 "new_situation_success_after_6"])
