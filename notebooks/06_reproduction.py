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
# # Reproduction in new situations: success rates, learning curves, scaffolding (Figs. 2-4)
#
# **Question.** How often does the robot stack the cylinder on the cube in situations it never
# saw, depending on the teacher (expert: objects moved progressively; naive: near-identical
# situations), the number of demonstrations, and the priors on the covariances (none; the paper's
# alpha rule, Eq. 3; the Bayesian cue model (d) of study 05, which learns the cue-tightness
# relation from expert sessions)? Does incremental teaching improve success
# demonstration by demonstration (Fig. 2), and does kinesthetic scaffolding with fading support
# rescue a poorly taught skill (Sec. II-C, Fig. 4)?
#
# **Protocol.** For each cell the teacher gives N demonstrations from one seed; the robot learns
# (GMM with K by BIC, GMR with the paper's covariance, product of the two object frames, geometric
# IK with the demonstrated elbow elevation) and is tested in new situations sampled over the
# reachable table from an independent stream of the same seed. Success is the physical check in
# PyBullet (cylinder resting upright on the cube after 1.5 s). 95% Wilson intervals.

# %%
# needs: speech_detector shape_prior  (derived data in data/processed this study reads; the report builds it first)
# runtime: ~505 s on 2 cores beside another study (the report starts long studies first)
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from cuebench.sim.loop.evaluate import evaluate
from cuebench.sim.loop.teaching import learning_curve, scaffolding
from cuebench.sim.workbench import plots, studies
from IPython.display import display

studies.start("06_reproduction")
SEED = studies.seed(0, name="sessions")
M = 30          # test situations per cell (cuebench evaluate --situations 100 for tighter intervals)
JOBS = 2

# %% [markdown]
# ## Success-rate table

# %%
cells = [("expert", 3, "none"), ("expert", 6, "none"), ("expert", 6, "alpha"),
         ("naive", 5, "none"), ("naive", 5, "alpha"), ("naive", 5, "bayes")]
rows = []
for teacher, n, priors in cells:
    r = evaluate(teacher, n, priors, M, SEED, jobs=JOBS)
    rows.append({"teacher": teacher, "demos": n, "priors": priors, "success": r["success_rate"],
                 "ci95 low": r["ci95"][0], "ci95 high": r["ci95"][1],
                 "median grasp error (mm)": 1e3 * np.nanmedian([np.nan if o["grasp_error"] is None else o["grasp_error"]
                                                              for o in r["outcomes"]]),
                 "episode (s)": r["timings"]["per_episode_s"]})
    studies.headline(f"success_{teacher}{n}_{priors}", r["success_rate"], fmt=".2f", ci=r["ci95"],
                     description=f"{teacher} teacher, {n} demos, priors={priors}, {M} new situations")
table = pd.DataFrame(rows)
display(table.round(3))

fig, ax = plt.subplots(figsize=(8, 3.8))
labels = [f"{r['teacher']} {r['demos']}\n{r['priors']}" for r in rows]
plots.plot_rates(ax, labels, table["success"].values, table[["ci95 low", "ci95 high"]].values)
ax.set_title(f"stacking success in {M} new situations (95% Wilson intervals)")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Learning curves: incremental teaching (Fig. 2)
# After each demonstration the model is updated incrementally (generative method with K re-chosen
# by BIC; no demonstration is kept) and tested in the same fresh situations.

# %%
N_MAX, M_CURVE = 6, 10
curves = {}
for teacher in ("expert", "naive"):
    for priors in ("none", "alpha"):
        curves[(teacher, priors)] = learning_curve(teacher, N_MAX, priors, M_CURVE, SEED, jobs=JOBS)
fig, axes = plt.subplots(1, 2, figsize=(12, 4), sharey=True)
for ax, teacher in zip(axes, ("expert", "naive")):
    for priors, ls in (("none", "-o"), ("alpha", "--s")):
        c = curves[(teacher, priors)]
        n = [r["demos"] for r in c]
        s = np.array([r["success_rate"] for r in c])
        lo = np.array([r["ci95"][0] for r in c])
        hi = np.array([r["ci95"][1] for r in c])
        ax.plot(n, s, ls, label=f"priors: {priors}")
        ax.fill_between(n, lo, hi, alpha=0.15)
    ax.set_xlabel("demonstrations")
    ax.set_title(f"{teacher} teacher ({M_CURVE} new situations)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
axes[0].set_ylabel("success rate")
axes[0].legend()
plt.tight_layout()
plt.show()
curve_table = pd.DataFrame([{"teacher": k[0], "priors": k[1], **{f"n={r['demos']}": r["success_rate"] for r in c}}
                            for k, c in curves.items()])
display(curve_table.round(2))
for (teacher, priors), c in curves.items():
    studies.headline(f"curve_{teacher}_{priors}_n{N_MAX}", c[-1]["success_rate"], fmt=".2f", ci=c[-1]["ci95"],
                     description=f"learning curve end: {teacher}, priors={priors}, {N_MAX} demos, {M_CURVE} situations")

# %% [markdown]
# ## Kinesthetic scaffolding (Sec. II-C)
# The naive teacher first gives 3 observational demonstrations. Then, attempt after attempt, the
# robot reproduces in 4 training situations; where it fails the teacher holds a subset of its
# joints and steers the hand along their own path with them (the robot drives the others), the
# encoders record the motion, and the model is updated incrementally if the corrected attempt
# stacked and the hand stayed within the grasp tolerance (20 mm, mean) of the teacher's own path.
# The scaffold fades: all four joints, then three, two, one, none. Three sessions (seeds), each
# tested after every attempt in the same 10 new situations; rates are pooled over the sessions.

# %%
from cuebench.sim.loop.evaluate import wilson  # noqa: E402

SCAF_SEEDS = (SEED, SEED + 1, SEED + 2)
scaf = {s: scaffolding("naive", 3, s, n_train=4, n_test=10, jobs=JOBS) for s in SCAF_SEEDS}
scaf_rows = []
for a in range(len(scaf[SEED])):
    rs = [scaf[s][a] for s in SCAF_SEEDS]
    k, n = sum(r["successes"] for r in rs), sum(r["situations"] for r in rs)
    errs = [r["correction_hand_error_mm"] for r in rs if r["correction_hand_error_mm"] is not None]
    scaf_rows.append({"attempt": a, "joints held": rs[0]["joints_corrected"],
                      "failures corrected": sum(r["corrections"] for r in rs),
                      "corrections learned": sum(r["learned"] for r in rs),
                      "mean hand deviation (mm)": np.mean(errs) if errs else np.nan,
                      **{f"seed {s}": r["success_rate"] for s, r in zip(SCAF_SEEDS, rs)},
                      "test success (pooled)": k / n, "ci95": tuple(round(x, 2) for x in wilson(k, n)),
                      "k": k, "n": n})
scaf_table = pd.DataFrame(scaf_rows)
display(scaf_table.drop(columns=["k", "n"]).round(2))
fig, ax = plt.subplots(figsize=(8, 3.8))
a = scaf_table["attempt"].values
pooled = scaf_table["test success (pooled)"].values
ci = np.array([wilson(r["k"], r["n"]) for r in scaf_rows])
for s in SCAF_SEEDS:
    ax.plot(a, scaf_table[f"seed {s}"], ".-", lw=0.8, alpha=0.5, label=f"session seed {s}")
ax.errorbar(a, pooled, yerr=np.abs(ci.T - pooled), fmt="o-", color="k", capsize=3, lw=2,
            label=f"pooled ({scaf_rows[0]['n']} test episodes per attempt)")
ax.set_xticks(a, ["observed only"] + [f"{i}: joints {r['joints held']}" for i, r in enumerate(scaf_rows[1:], 1)],
              rotation=20, fontsize=8)
ax.set_ylabel("test success")
ax.set_ylim(-0.02, 1.02)
ax.legend(fontsize=8)
ax.set_title("kinesthetic scaffolding: success over attempts as the support fades")
plt.tight_layout()
plt.show()
last = scaf_rows[-1]
studies.headline("scaffold_before", pooled[0], fmt=".2f", ci=list(ci[0]),
                 description=f"naive, 3 observed demos, before scaffolding ({scaf_rows[0]['n']} episodes, 3 sessions)")
studies.headline("scaffold_after", pooled[-1], fmt=".2f", ci=list(ci[-1]),
                 description="after the faded scaffold (robot alone at the last attempt)")
studies.headline("scaffold_learned", int(scaf_table["corrections learned"].sum()), fmt="d",
                 description=f"corrections learned of {int(scaf_table['failures corrected'].sum())} made (3 sessions)")

# %% [markdown]
# ## One reproduction, animated

# %%
from cuebench.sim.loop.reproduce import learn, reproduce
from cuebench.sim.teacher.sessions import new_situations, session_demos
from cuebench.sim.world.stacking import StackingWorld

gif = studies.report_dir() / "studies" / "06_reproduction" / "reproduction.gif"
gif.parent.mkdir(parents=True, exist_ok=True)
model = learn(session_demos("expert", 6, SEED, cues=False))
sit = new_situations(1, SEED + 7)[0]
with StackingWorld() as world:
    res = reproduce(model, sit, world, gif=gif, frame_every=0.2, size=(320, 240))
print("success:", res.success, "| grasp error (mm):", round(1e3 * res.grasp_error, 1),
      "| drop error (mm):", round(1e3 * res.drop_error, 1))
studies.embed_image(gif, alt="reproduction of the stacking skill in a new situation")

# %% [markdown]
# **Conclusion.** The table and curves are the paper's claims made measurable: an expert's few
# demonstrations in varied situations generalize; a naive teacher's near-identical ones do not,
# and the social priors help them (the Bayesian model (d) far more than the alpha rule).
# Scaffolding adds demonstrations in the robot's own body where it fails. In the last measured run
# (3 sessions, 30 test episodes per attempt) pooled success went from 0.23 with the observed
# demonstrations alone to 0.83 after the first, fully held attempt and stayed at 0.80 with the
# robot acting alone at the end; corrections with 3 or 2 joints held were learned when they kept the
# hand near the teacher's path (8-20 mm), and with one joint held none could (40 mm), so they were
# not learned. Two choices make the gain hold (`sim/teaching.py`): the teacher steers the hand with
# the joints held instead of copying their own joint angles, and a correction is learned only if it
# stacked within the grasp tolerance of the teacher's path; without them the same protocol lost the
# gain as the support faded (0.47 -> 0.00, one session). Interval widths at M = 30 are about
# +-15 points: for decisions use `cuebench evaluate --situations 100` (closing numbers of the
# evaluation are in the README).

# %%
# The success-rate figure of the first section is the key figure (redrawn: `fig` is the scaffold's now).
key_fig, key_ax = plt.subplots(figsize=(8, 3.8))
plots.plot_rates(key_ax, labels, table["success"].values, table[["ci95 low", "ci95 high"]].values)
key_ax.set_title(f"stacking success in {M} new situations (95% Wilson intervals)")
key_fig.tight_layout()
plt.close(key_fig)
rate = {(r["teacher"], r["demos"], r["priors"]): r["success"] for r in rows}
studies.verdict(
    question="Does the skill generalize to new situations, by teacher and priors, and does scaffolding help?",
    sentence=(f"In {M} new situations the expert's 6 demonstrations succeed at {rate[('expert', 6, 'none')]:.2f}, "
              f"the naive teacher's 5 at {rate[('naive', 5, 'none')]:.2f} without priors, "
              f"{rate[('naive', 5, 'alpha')]:.2f} with Eq. 3 and {rate[('naive', 5, 'bayes')]:.2f} with the "
              f"Bayesian priors; kinesthetic scaffolding takes the naive robot from {pooled[0]:.2f} to "
              f"{pooled[-1]:.2f}."),
    key_figure=key_fig,
    key_numbers=["success_expert6_none", "success_naive5_none", "success_naive5_bayes", "scaffold_after"])
