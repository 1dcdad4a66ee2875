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
# # Reproduction in new situations: success over teacher sessions (Figs. 2-4)
#
# **Question.** How often does the robot stack the cylinder on the cube in situations it never
# saw, depending on the teacher (expert: demonstrations spread over the table; naive: near-copies
# of one situation) and the priors on the covariances (none; the paper's alpha rule, Eq. 3; the
# Bayesian cue model of study 05)? And how much of that is the teacher's session rather than the
# method?
#
# **Protocol.** `cuebench experiment` on evaluation sessions (`cuebench.sim.loop.population_experiments`,
# built once into `data/processed/` by the report): each session is an independent simulated teacher
# (seed derived from the evaluation base seed and the session index, disjoint from the development
# sessions the tuned constants come from); within a session every condition learns from the same
# demonstrations (GMM with K by BIC, GMR with the paper's covariance, product of the two object frames,
# geometric IK) and is tested in the same new situations (paired). Success is the physical check in
# PyBullet. Population success in a new session and every contrast come from the hierarchical logistic
# model of `models/success_analysis/success.py` (condition effects, a session effect and a situation-within-session
# effect shared by the conditions; the population success is each session's expected success under the
# model averaged with Bayesian-bootstrap weights over the sessions), with 94% HDIs; the exact sign test
# over sessions is shown beside it.
#
# **Rule for the conclusions (fixed before the data, `sim/workbench/population_view.py`).** A condition
# "succeeds more often" than another when the 94% HDI of the population difference lies above 0, "less
# often" when below, and is "not told apart" otherwise; an unconverged success model gives no conclusion,
# and a significant sign test pointing the other way is shown as a disagreement.
#
# Learning curves and kinesthetic scaffolding over sessions are in study 09.

# %%
# needs: experiment_naive experiment_expert arm_comparison_panda experiment_voice  (derived data in data/processed this study reads; the report builds it first)
import matplotlib.pyplot as plt
import numpy as np
from cuebench.sim.loop import population_experiments
from cuebench.sim.workbench import population_view as pv
from cuebench.sim.workbench import studies
from IPython.display import display

studies.start("06_reproduction")
SEED = studies.seed(0, name="animation session")
runs = {name: population_experiments.load(name) for name in ("naive", "expert")}
for name, (ds, summary) in runs.items():
    d = summary["diagnostics"]
    print(f"{name}: {ds.attrs['teacher']} teacher, {ds.attrs['demos']} demos, {ds.sizes['session']} sessions x "
          f"{ds.sizes['situation']} situations; success model R-hat max {d['r_hat_max']:.3f}, bulk ESS min "
          f"{d['ess_bulk_min']:.0f}, divergences {d['divergences']}, converged: {d['converged']}")

# %% [markdown]
# ## Success by condition: pooled, per session, and in a new session

# %%
for name, (ds, summary) in runs.items():
    print(f"{name} teacher")
    display(pv.population_table(summary).round(3))
    display(pv.contrast_table(summary).round(3))

fig, axes = plt.subplots(1, 2, figsize=(13, 4.6), gridspec_kw={"width_ratios": [3, 1.2]}, sharey=True)
for ax, (name, (ds, summary)) in zip(axes, runs.items()):
    pv.plot_paired_sessions(ax, summary, title=f"{name} teacher, {ds.attrs['demos']} demos: "
                                               f"{ds.sizes['session']} sessions x {ds.sizes['situation']} situations")
axes[0].legend(fontsize=8, loc="upper left")
axes[1].set_ylabel("")
plt.tight_layout()
plt.show()

for name, (ds, summary) in runs.items():
    for cond, c in summary["conditions"].items():
        key = f"{name}{ds.attrs['demos']}_{cond.replace('-', '_')}"
        studies.headline(f"success_{key}", c["population"]["mean"], fmt=".2f", ci=c["population"]["hdi94"],
                         scope=f"{ds.sizes['session']} evaluation sessions",
                         description=f"{name} teacher, {ds.attrs['demos']} demos, {cond}: population success in a new "
                                     f"session (94% HDI; {ds.sizes['session']} sessions x {ds.sizes['situation']})")
converged = {name: int(bool(s["diagnostics"]["converged"])) for name, (_, s) in runs.items()}
studies.headline("success_model_converged", int(all(converged.values())), fmt="d",
                 description="1 when the success model converged for both experiments (R-hat, ESS, divergences)")

# %% [markdown]
# ## Where the failures are: grasp and drop errors
# Median errors over the episodes that reached each stage (the grasp is attempted once, so a missed
# grasp ends the episode).

# %%
import pandas as pd  # noqa: E402

rows = []
for name, (ds, _) in runs.items():
    for cond in ds["condition"].values:
        e = ds.sel(condition=cond)
        rows.append({"teacher": name, "condition": str(cond), "success": float(e["success"].mean()),
                     "median grasp error (mm)": 1e3 * float(e["grasp_error"].median(skipna=True)),
                     "episodes with a grasp error > 20 mm": float((e["grasp_error"] > 0.02).mean()),
                     "median drop error (mm)": 1e3 * float(e["drop_error"].median(skipna=True))})
display(pd.DataFrame(rows).round(3))

# %% [markdown]
# ## A second arm: the Franka Panda
# The skill is learned in task space (object frames), so another arm reproduces the same
# demonstrations through its own IK (`cuebench experiment --robot panda`): the Panda of
# `pybullet_data`, mounted behind the table so that the situations (their HOAP-3 size) lie in its
# workspace, its redundancy resolved in the null space toward a comfortable posture. This is a
# comparison at a stated size, not a population design: the expert design's first 4 sessions (the
# same demonstrations), 5 new situations each (`population_experiments.ARM_COMPARISON`; the Panda's
# episodes cost about twice HOAP-3's), so its numbers are pooled success over those episodes with
# Wilson intervals, and say nothing about a new session. HOAP-3's numbers beside it are from the
# expert design's same sessions (their own 10 situations each).

# %%
from cuebench.sim.loop.evaluate import wilson  # noqa: E402

panda_ds = population_experiments.load_arm_comparison()
hoap_ds = runs["expert"][0].isel(session=slice(0, panda_ds.sizes["session"]))
rows = []
for robot, e_ds in (("HOAP-3", hoap_ds), ("Panda", panda_ds)):
    for cond in e_ds["condition"].values:
        e = e_ds["success"].sel(condition=cond)
        k, n = int(e.sum()), int(e.size)
        rows.append({"arm": robot, "condition": str(cond), "sessions x situations": f"{e_ds.sizes['session']} x "
                     f"{e_ds.sizes['situation']}", "successes": f"{k}/{n}", "success": k / n,
                     "pooled 95% (Wilson)": tuple(round(v, 2) for v in wilson(k, n))})
        if robot == "Panda":
            size = f"{panda_ds.sizes['session']} sessions x {panda_ds.sizes['situation']} situations"
            studies.headline(f"success_panda_expert6_{str(cond).replace('-', '_')}", k / n, fmt=".2f",
                             ci=wilson(k, n), scope=f"{size} (a stated-size comparison)",
                             description=f"the Franka Panda, expert teacher, 6 demos, {cond}: pooled success "
                                         f"over {n} episodes (95% Wilson interval)")
display(pd.DataFrame(rows).round(3))

# %% [markdown]
# ## The teacher's real voice
# The narration above is espeak-ng's. Here the naive design's first sessions are heard in a real voice
# (`cuebench experiment --voice real`, `cuebench.sim.teacher.real_voice`): recordings of a corpus speaker the
# default speech detector was not trained on (`NARRATION_SPEAKERS` of `cuebench.sim.teacher.real_corpus`: the
# held-out man and woman recorded at 16 kHz or more with the most audio; one of them per session), never
# enrolled, with the phrase-final word of each event's phrase stressed by PSOLA at the teacher's "this" and
# "there". The sessions, demonstrations and test situations are the naive experiment's; only the narration the
# robot hears, and so the default cue model's covariance scale, differs. Same model and rule as above.

# %%
from cuebench.sim.loop import voice_experiment  # noqa: E402
from cuebench.sim.teacher.real_corpus import NARRATION_SPEAKERS  # noqa: E402

# what the default detector hears of each narrator (8 narrations each, the same event times)
display(voice_experiment.hearing(n=8, seed=SEED).round(3))
voice_ds, voice_s = voice_experiment.load()
vd = voice_s["diagnostics"]
print(f"real voice ({', '.join(NARRATION_SPEAKERS)}): naive teacher, {voice_ds.attrs['demos']} demos, "
      f"{voice_ds.sizes['session']} sessions x {voice_ds.sizes['situation']} situations; success model R-hat max "
      f"{vd['r_hat_max']:.3f}, bulk ESS min {vd['ess_bulk_min']:.0f}, divergences {vd['divergences']}, "
      f"converged: {vd['converged']}; the real-voice run cost {voice_ds.attrs['real_preparation_cpu_s']:.0f} s CPU "
      f"preparing sessions and {voice_ds.attrs['real_episodes_cpu_s']:.0f} s in episodes")
display(pv.population_table(voice_s).round(3))
display(pv.contrast_table(voice_s).round(3))
print("-", pv.sentence(voice_s, "bayes-real", "bayes-espeak", "the Bayesian priors with the real voice",
                       "the same priors with espeak"))
for cond in ("bayes-espeak", "bayes-real"):
    c = voice_s["conditions"][cond]["population"]
    studies.headline(f"success_naive5_{cond.replace('-', '_')}", c["mean"], fmt=".2f", ci=c["hdi94"],
                     scope=f"{voice_ds.sizes['session']} evaluation sessions",
                     description=f"naive teacher, 5 demos, bayes narrated by {cond.split('-')[1]}: population success "
                                 f"in a new session (94% HDI; {voice_ds.sizes['session']} sessions x "
                                 f"{voice_ds.sizes['situation']}, paired)")
vc = pv.contrast(voice_s, "bayes-real", "bayes-espeak")
studies.headline("success_naive5_real_minus_espeak", vc["mean"], fmt="+.2f", ci=vc["hdi94"],
                 scope=f"{voice_ds.sizes['session']} evaluation sessions",
                 description="naive teacher, bayes: population success with the real voice minus espeak (94% HDI)")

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
# **Conclusion.** Computed from the experiments above with the rule stated at the top (the sentences
# below are built from the numbers; nothing here is typed).

# %%
naive_s, expert_s = runs["naive"][1], runs["expert"][1]
lines = [pv.sentence(naive_s, "bayes", "none", "naive: the Bayesian priors", "no priors"),
         pv.sentence(naive_s, "alpha", "none", "naive: Eq. 3 at alpha 0.5", "no priors"),
         pv.sentence(naive_s, "bayes", "alpha-tuned", "naive: the Bayesian priors", "Eq. 3 at the tuned alpha"),
         pv.sentence(naive_s, "bayes-placebo", "none", "naive: the placebo (cues rolled in time)", "no priors"),
         pv.sentence(expert_s, "alpha", "none", "expert: Eq. 3 at alpha 0.5", "no priors"),
         pv.sentence(voice_s, "bayes-real", "bayes-espeak", f"naive, first {voice_ds.sizes['session']} sessions: "
                     "the Bayesian priors with the real voice", "the same priors with espeak")]
for ln in lines:
    print("-", ln)
pop = {name: {c: v["population"]["mean"] for c, v in s["conditions"].items()} for name, (_, s) in runs.items()}
studies.verdict(
    question="In new situations and a new teacher session, how often does the skill succeed, by teacher and priors?",
    sentence=(f"Over {runs['naive'][0].sizes['session']} evaluation sessions a new naive session succeeds at "
              f"{pop['naive']['none']:.2f} without priors, {pop['naive']['alpha']:.2f} with Eq. 3 and "
              f"{pop['naive']['bayes']:.2f} with the Bayesian priors, an expert session at {pop['expert']['none']:.2f}; "
              f"the Bayesian priors against none: {pv.finding(pv.contrast(naive_s, 'bayes', 'none'), naive_s['diagnostics']['converged'])}."),
    key_figure=fig,
    key_numbers=["success_expert6_none", "success_naive5_none", "success_naive5_alpha", "success_naive5_bayes"])
