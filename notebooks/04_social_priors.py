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
# # Social cues as priors for a naive teacher (Fig. 5, Eq. 3)
#
# **Question.** A naive teacher gives five demonstrations in nearly the same situation, so
# cross-situational statistics cannot tell which object matters when: the GMR envelopes in the
# two object frames are about equally thin everywhere. The paper multiplies each frame's GMR
# covariances by $1 - \alpha\, \bar p^G_{i,j} \bar p^S_j$ (Eq. 3), using the teacher's gaze (Eq. 1)
# and speech (Eq. 2) averaged over the demonstrations. How much thinner do the envelopes get at
# the grasp and at the release, and does the robot then generalize to new situations?
#
# **Data.** Five observational demonstrations by the naive simulated teacher, annotated with the
# gaze saliency of each object (head cone, Table II) and the speech attention of the narration
# "You take THIS and you put it THERE" (prosody HMMs, Table III).
#
# **Model.** GMM (K by BIC) and GMR (paper's covariance) per object frame, without priors and with
# the alpha rule at the paper's $\alpha = 0.5$.

# %%
# needs: speech_detector experiment_naive  (derived data in data/processed this study reads; the report builds it first)
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from cuebench.models.cues.fusion import apply_alpha
from cuebench.models.mixtures.skill import frame_data
from cuebench.sim.loop.reproduce import learn
from cuebench.sim.teacher.sessions import session_demos
from cuebench.sim.workbench import plots, skillplots, studies
from IPython.display import display

studies.start("04_social_priors")
SEED = studies.seed(0, name="session")
ALPHA = 0.5
naive = session_demos("naive", 5, SEED, cues=True)
expert = session_demos("expert", 5, SEED, cues=True)
t = naive["time"].values
events = {"grasp": float(naive["grasp_time"].mean()), "release": float(naive["release_time"].mean())}
spread = {name: float(np.sqrt(ds[["position_cylinder", "position_cube"]].to_array().var("demo").sum("space").mean()))
          for name, ds in (("naive", naive), ("expert", expert))}
print("object position spread across demonstrations (rms, m):", {k: round(v, 4) for k, v in spread.items()})

# %% [markdown]
# ## The cues, averaged over the five demonstrations (Eq. 3's weight)

# %%
from cuebench.models.cues.fusion import joint_cue

pg, ps = naive["p_gaze"].values, naive["p_speech"].values
w = joint_cue(pg, ps)
fig, axes = plt.subplots(3, 1, figsize=(9, 6), sharex=True)
plots.plot_saliency(axes[0], t, pg.mean(0), list(naive["object"].values))
axes[0].set_title(r"mean gaze saliency $\bar p^G$ (Eq. 1)")
axes[1].plot(t, ps.mean(0), color="k")
axes[1].set_ylabel(r"$\bar p^S$")
axes[1].set_title(r"mean speech attention $\bar p^S$ (Eq. 2)")
for j, obj in enumerate(naive["object"].values):
    axes[2].plot(t, w[:, j], label=obj, **plots.object_style(obj))
axes[2].set_ylabel(r"$\bar p^G \bar p^S$")
axes[2].set_xlabel("t (s)")
axes[2].legend()
axes[2].set_title("joint spotlight per object")
for ax in axes:
    plots.mark_events(ax, events, label=False)
    ax.set_ylim(-0.05, 1.05)
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Fig. 5: data and GMM, GMR without priors, GMR with priors
# Rows: the hand's lateral coordinate relative to the cylinder and to the cube.

# %%
model = learn(naive, random_state=SEED)
m0, c0 = model.local()
c1 = apply_alpha(c0, model.joint_cue(), ALPHA)                       # Eq. 3
fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
for row, obj in enumerate(model.objects_):
    X = frame_data(naive, obj)
    ax = axes[row, 0]
    skillplots.demo_lines(ax, t, X, "y")
    skillplots.gmm_ellipses(ax, model.frame_gmms_[obj], "y")
    ax.set_title(f"{obj} frame: data and GMM (K = {model.frame_gmms_[obj].n_components_})")
    ax.set_ylabel(f"$y^{{({obj})}}$ (m)")
    skillplots.frame_panel(axes[row, 1], t, X, m0[row], c0[row], "y", obj, events, title="GMR, statistics only")
    skillplots.frame_panel(axes[row, 2], t, X, m0[row], c1[row], "y", obj, events,
                           title=rf"GMR with priors (Eq. 3, $\alpha$ = {ALPHA})")
for ax in axes[0]:
    ax.set_xlabel("")
axes[1, 0].set_xlabel("t (s)")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## The thinning, measured
# Envelope sd $\sqrt{\mathrm{tr}\,\hat\Sigma/3}$ at the mean grasp and release times, without and
# with priors, and the envelope's dynamic range (max/min sd over time) for the naive and the
# expert teacher (statistics only): the naive envelopes vary much less.

# %%
ig, ir = int(np.argmin(abs(t - events["grasp"]))), int(np.argmin(abs(t - events["release"])))
sd0, sd1 = skillplots.sd_profile(c0), skillplots.sd_profile(c1)
model_e = learn(expert, random_state=SEED)
sde = skillplots.sd_profile(model_e.local()[1])
rows = []
for j, obj in enumerate(model.objects_):
    rows.append({"frame": obj, "sd at grasp, none (mm)": 1e3 * sd0[j, ig], "sd at grasp, alpha (mm)": 1e3 * sd1[j, ig],
                 "sd at release, none (mm)": 1e3 * sd0[j, ir], "sd at release, alpha (mm)": 1e3 * sd1[j, ir],
                 "range naive (max/min)": sd0[j].max() / sd0[j].min(), "range expert (max/min)": sde[j].max() / sde[j].min()})
table = pd.DataFrame(rows).set_index("frame")
display(table.round(2))
thin_grasp = table.loc["cylinder", "sd at grasp, alpha (mm)"] / table.loc["cylinder", "sd at grasp, none (mm)"]
thin_drop = table.loc["cube", "sd at release, alpha (mm)"] / table.loc["cube", "sd at release, none (mm)"]
print(f"cylinder envelope at the grasp x {thin_grasp:.3f}, cube envelope at the release x {thin_drop:.3f} "
      f"(the alpha rule's floor is sqrt(1 - alpha) = {np.sqrt(1 - ALPHA):.3f})")
studies.headline("thinning_cylinder_at_grasp", thin_grasp, fmt=".3f", scope="one session",
                 description="cylinder-frame envelope sd with/without Eq. 3 at the grasp (naive, 5 demos)")
studies.headline("thinning_cube_at_release", thin_drop, fmt=".3f", scope="one session",
                 description="cube-frame envelope sd with/without Eq. 3 at the release (naive, 5 demos)")

fig, ax = plt.subplots(figsize=(9, 3.5))
for j, obj in enumerate(model.objects_):
    st = plots.object_style(obj)
    ax.plot(t, 1e3 * sd0[j], color=st["color"], ls=":", label=f"{obj}, statistics only")
    ax.plot(t, 1e3 * sd1[j], color=st["color"], ls="-", label=f"{obj}, with priors")
plots.mark_events(ax, events, label=False)
ax.set_yscale("log")
ax.set_xlabel("t (s)")
ax.set_ylabel("envelope sd (mm)")
ax.legend(ncol=2, fontsize=8)
ax.set_title("naive teacher: envelope size per frame, without and with social priors")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Does it generalize? A new naive session, without and with Eq. 3
# Population success over the evaluation sessions of the report's naive experiment (study 06 shows all
# its conditions): each session's 5 demonstrations and new situations are shared by the conditions
# (paired). `alpha-tuned` is Eq. 3 at the alpha chosen on development sessions
# (`cuebench.sim.loop.protocol.TUNED_ALPHA`), never on these. Rule (before the data): Eq. 3 "helps" when
# the 94% HDI of its population difference from no priors lies above 0 (`population_view.finding`).

# %%
from cuebench.sim.loop import population_experiments  # noqa: E402
from cuebench.sim.workbench import population_view as pv  # noqa: E402

exp, exp_summary = population_experiments.load("naive")
pop_table = pv.population_table(exp_summary).loc[["none", "alpha", "alpha-tuned"]]
display(pop_table.round(3))
display(pv.contrast_table(exp_summary).loc[["alpha - none", "alpha-tuned - none"]].round(3))
fig_pop, ax = plt.subplots(figsize=(7, 4))
pv.plot_paired_sessions(ax, exp_summary, ["none", "alpha", "alpha-tuned"],
                        title=f"naive, 5 demos: {exp.sizes['session']} sessions x {exp.sizes['situation']} situations")
ax.legend(fontsize=8)
plt.tight_layout()
plt.show()
TUNED = float(exp.attrs["alpha_tuned"])
for cond in ("none", "alpha", "alpha-tuned"):
    c = exp_summary["conditions"][cond]
    studies.headline(f"naive5_success_{cond.replace('-', '_')}", c["population"]["mean"], fmt=".2f",
                     ci=c["population"]["hdi94"], scope=f"{exp.sizes['session']} evaluation sessions",
                     description=f"naive teacher, 5 demos, {cond}: population success in a new session "
                                 f"({exp.sizes['session']} evaluation sessions x {exp.sizes['situation']})")
conv = bool(exp_summary["diagnostics"]["converged"])
found = {c: pv.finding(pv.contrast(exp_summary, c, "none"), conv) for c in ("alpha", "alpha-tuned")}
print("-", pv.sentence(exp_summary, "alpha", "none", f"Eq. 3 at alpha {ALPHA}", "no priors"))
print("-", pv.sentence(exp_summary, "alpha-tuned", "none", f"Eq. 3 at the tuned alpha {TUNED}", "no priors"))

# %% [markdown]
# **Conclusion.** With near-identical situations the statistics alone leave both frames about equally
# constrained (the small dynamic range of the envelope, compared with the expert's). The joint
# spotlight of gaze and speech picks out the grasp for the cylinder and the release for the cube, and
# Eq. 3 thins those envelopes, at $\alpha = 0.5$ by at most $\sqrt{1-\alpha} \approx 0.71$ in sd. Whether
# that makes a new naive session generalize is the population contrast above, stated by the rule in
# the verdict below. Study 05 asks whether a Bayesian treatment does better, study 07 varies $\alpha$.

# %%
studies.verdict(
    question="Do gaze and speech priors (Eq. 3) make a naive teacher's 5 demonstrations generalize to new situations?",
    sentence=(f"Eq. 3 at alpha {ALPHA} thins the cylinder envelope at the grasp by x{thin_grasp:.2f} and the cube "
              f"envelope at the release by x{thin_drop:.2f} (floor {np.sqrt(1 - ALPHA):.2f}); over "
              f"{exp.sizes['session']} new naive sessions success is {exp_summary['conditions']['none']['population']['mean']:.2f} "
              f"without priors, {exp_summary['conditions']['alpha']['population']['mean']:.2f} with Eq. 3 "
              f"({found['alpha']} vs none) and {exp_summary['conditions']['alpha-tuned']['population']['mean']:.2f} at the "
              f"tuned alpha {TUNED} ({found['alpha-tuned']} vs none)."),
    key_figure=fig_pop,
    key_numbers=["naive5_success_none", "naive5_success_alpha", "naive5_success_alpha_tuned",
                 "thinning_cylinder_at_grasp"])
