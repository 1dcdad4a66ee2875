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
# # Teaching over sessions: learning curves, and kinesthetic scaffolding against its control (Figs. 2, 4)
#
# **Question.** Does incremental teaching raise success demonstration by demonstration (Fig. 2),
# for the expert and the naive teacher, with and without the paper's cue priors (Eq. 3)? And do
# kinesthetic corrections with a fading scaffold (Sec. II-C) help *beyond* what the same number of
# ordinary demonstrations in the same situations would do?
#
# **Protocol.** Evaluation sessions only: session seeds
# `session_seeds(EVALUATION_BASE_SEED + 900, S)` (offset 900 keeps these teacher sessions apart from
# the other studies' evaluation sessions, which use offsets below it; the development seeds are never
# used). *Learning curves:* per session the teacher gives 6 demonstrations; after each one the model is
# updated incrementally (generative EM, K by BIC, no demonstration kept) and tested in the same M new
# situations with priors `none` and `alpha` (Eq. 3 at 0.5; one model serves both, the cues do not enter
# the GMMs). *Scaffolding:* the naive teacher gives 3 observed demonstrations; at each of 5 attempts the
# robot reproduces in 4 training situations; where it fails the teacher holds the joints of the schedule
# (all four, then 3, 2, 1, none) and steers the hand along their own path; a correction is learned when
# the corrected attempt stacked and the hand stayed within 20 mm (mean) of the teacher's own path.
# *Control:* the same session, the same start, and at every attempt the same number of ordinary
# observational demonstrations by the teacher in the same training situations where the scaffold
# learned a correction, learned the same way, tested in the same M situations (paired). The first
# attempt, with all four joints held, is then the teacher's own motion in new situations on both
# arms, read through the encoders (scaffold) or the orientation sensors (control).
#
# **Analysis.** The hierarchical success model (`cuebench.models.success_analysis.success.fit_success`): conditions
# are (prior, demonstrations) per teacher, or (arm, attempt) for scaffolding; the session effect
# and the situation-within-session effect are shared by the conditions, which were tested in the
# same situations. Population success in a new session (the sessions' expected success, Bayesian
# bootstrap over sessions) with 94% HDIs; R-hat, bulk ESS and
# divergences are shown, and a fit that fails them gives no conclusion.
#
# **Rules, stated before the data** (`cuebench.sim.loop.teaching.conclude`): a contrast a - b is
# "better" when its 94% HDI lies above 0, "worse" below, else "undetermined"; "not converged" when the
# fit failed its checks. (1) *Teaching helps* for a teacher and prior when (6 demos) - (1 demo) is
# better. (2) *The cue prior helps* at 6 demos when alpha - none is better. (3) *Kinesthetic
# corrections help beyond more demonstrations* when scaffold - control at the last attempt is better;
# they are no better than ordinary demonstrations when undetermined, and worse when worse.
#
# **Acceptance rule: what a teacher can know.** The rule (`accept_correction`) uses (a) whether the
# corrected attempt stacked: the teacher guided and watched that attempt, so yes; (b) the mean distance
# between the hand and the teacher's own hand path for that attempt (`hand_deviation`): how far the arm
# strayed from where the teacher was moving it, so yes, the reference is the teacher's own intended
# motion; the simulation measures it exactly where a person judges it by eye. The threshold, 20 mm, is
# a fixed constant (the world's grasp tolerance), set before these sessions. Nothing in the rule uses the
# test situations, the robot's model or anything only the simulator knows, so the study reports it one
# way.
#
# **Scale and budget.** S = 5 sessions (the least the question allows) and M = 6 test situations
# per session. Every point of a curve costs a BIC sweep per frame (the incremental update) plus M
# episodes per prior, and every learned correction a sweep too; the report's 15-minute budget leaves
# this study about 4 minutes on 2 cores, and the run time is recorded below (`teaching_runtime`,
# `teaching_fit_time`). Six situations x five sessions give 30 paired episodes per point; the
# session-level intervals are wide, and the study says so rather than pooling episodes as if
# sessions did not differ. `CUEBENCH_SMALL=1` runs a smoke-test scale (2 sessions, 2 situations).

# %%
# needs: speech_detector  (the cue annotation of the alpha curves; no Bayesian priors)
import os
import time

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from cuebench.models.success_analysis.success import fit_success
from cuebench.sim.cores import available_cores
from cuebench.sim.loop.experiment import session_seeds
from cuebench.sim.loop.protocol import EVALUATION_BASE_SEED
from cuebench.sim.loop.teaching import (
    DEFAULT_SCHEDULE,
    conclude,
    learning_curves,
    scaffolding_with_control,
)
from cuebench.sim.workbench import studies
from IPython.display import display
from joblib import Parallel, delayed

studies.start("09_teaching")
OFFSET = 900
SMALL = os.environ.get("CUEBENCH_SMALL") == "1"
S, M, N_MAX = (2, 2, 2) if SMALL else (5, 6, 6)
SCHEDULE = ((0, 1, 2, 3), ()) if SMALL else DEFAULT_SCHEDULE
SESSIONS = session_seeds(studies.seed(EVALUATION_BASE_SEED + OFFSET, name="sessions_base"), S)
TEACHERS, PRIORS = ("expert", "naive"), ("none", "alpha")
JOBS = available_cores()   # the report gives each of its two tasks one core
SCOPE = f"{S} sessions"
print("sessions:", SESSIONS)

# %% [markdown]
# ## Runs
# One task per (teacher, session) for the curves and one per session for scaffold + control, on
# `JOBS` workers, the longest (scaffolding) first.

# %%


def run(kind, teacher, seed):
    if kind == "scaffold":
        return scaffolding_with_control(teacher, 3, seed, schedule=SCHEDULE, n_train=4, n_test=M)
    return learning_curves(teacher, N_MAX, PRIORS, M, seed)


tasks = [("scaffold", "naive", s) for s in SESSIONS] + [("curve", t, s) for t in TEACHERS for s in SESSIONS]
t0 = time.perf_counter()
results = Parallel(n_jobs=JOBS)(delayed(run)(*task) for task in tasks)
run_s = time.perf_counter() - t0
out = dict(zip(tasks, results))
print(f"{len(tasks)} tasks in {run_s:.0f} s")


FIT_S = []


def fit(y, names, pairs):
    """fit_success, refitted once with more tuning if it fails its checks (never used silently)."""
    t = time.perf_counter()
    r = fit_success(y, names, pairs=pairs, seed=0, cores=JOBS)
    if not r["diagnostics"]["converged"]:
        r = fit_success(y, names, pairs=pairs, seed=0, tune=3000, target_accept=0.99, cores=JOBS)
    FIT_S.append(time.perf_counter() - t)
    d = r["diagnostics"]
    print(f"R-hat max {d['r_hat_max']:.3f}, bulk ESS min {d['ess_bulk_min']:.0f}, divergences {d['divergences']}, "
          f"converged: {d['converged']}")
    return r


def interval(x):
    return f"{x['mean']:.2f} [{x['hdi94'][0]:.2f}, {x['hdi94'][1]:.2f}]"


# %% [markdown]
# ## Learning curves (Fig. 2), over sessions

# %%
NS = list(range(1, N_MAX + 1))
curve_fits, curve_y = {}, {}
for teacher in TEACHERS:
    names = [f"{p} n={n}" for p in PRIORS for n in NS]
    y = np.array([[out[("curve", teacher, s)][p][n - 1]["outcomes"] for s in SESSIONS] for p in PRIORS for n in NS])
    pairs = [(f"{p} n={N_MAX}", f"{p} n=1") for p in PRIORS] + [(f"alpha n={N_MAX}", f"none n={N_MAX}")]
    print(teacher, end=": ")
    curve_fits[teacher], curve_y[teacher] = fit(y, names, pairs), y
curve_table = pd.DataFrame([{"teacher": t, "priors": p, **{f"n={n}": interval(curve_fits[t]["conditions"][f"{p} n={n}"]
                                                                              ["population"]) for n in NS}}
                            for t in TEACHERS for p in PRIORS])
display(curve_table)

fig, axes = plt.subplots(1, 2, figsize=(12, 4), sharey=True)
for ax, teacher in zip(axes, TEACHERS):
    for p, color in zip(PRIORS, ("C0", "C1")):
        cond = curve_fits[teacher]["conditions"]
        rates = np.array([cond[f"{p} n={n}"]["session_rates"] for n in NS])   # (n, session)
        ax.plot(NS, rates, color=color, lw=0.7, alpha=0.35)
        pop = [cond[f"{p} n={n}"]["population"] for n in NS]
        ax.plot(NS, [x["mean"] for x in pop], "o-", color=color, lw=2, label=f"priors: {p} (population)")
        ax.fill_between(NS, [x["hdi94"][0] for x in pop], [x["hdi94"][1] for x in pop], color=color, alpha=0.15)
    ax.set_xlabel("demonstrations (learned incrementally)")
    ax.set_title(f"{teacher} teacher: thin lines = {S} sessions ({M} situations each)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
axes[0].set_ylabel("success in new situations")
axes[0].legend(fontsize=8)
plt.tight_layout()
plt.show()
curve_fig = fig

contrasts = {(t, c["a"], c["b"]): c for t in TEACHERS for c in curve_fits[t]["contrasts"]}
for teacher in TEACHERS:
    for p in PRIORS:
        pop = curve_fits[teacher]["conditions"][f"{p} n={N_MAX}"]["population"]
        studies.headline(f"curve_{teacher}_{p}_n{N_MAX}", pop["mean"], fmt=".2f", ci=pop["hdi94"], scope=SCOPE,
                         description=f"population success, {teacher}, priors={p}, after {N_MAX} incremental demos "
                                     f"(94% HDI)")
        c = contrasts[(teacher, f"{p} n={N_MAX}", f"{p} n=1")]
        studies.headline(f"curve_gain_{teacher}_{p}", c["mean"], fmt="+.2f", ci=c["hdi94"], scope=SCOPE,
                         description=f"{teacher}, priors={p}: success after {N_MAX} demos minus after 1")
display(pd.DataFrame([{"teacher": t, "a - b": f"{a} - {b}", "mean [94% HDI]": interval(c),
                       "P(a > b)": round(c["p_a_better"], 3), "sessions a/b better":
                       f"{c['sessions_a_better']}/{c['sessions_b_better']}", "sign test p": round(c["exact_p"], 3),
                       "rule": conclude(c, curve_fits[t]["diagnostics"])} for (t, a, b), c in contrasts.items()]))

# %% [markdown]
# ## Kinesthetic scaffolding against its observational control (Sec. II-C)

# %%
A = len(SCHEDULE)
arms = {arm: [out[("scaffold", "naive", s)][arm] for s in SESSIONS] for arm in ("scaffold", "control")}
names = ["before"] + [f"{arm} {a}" for arm in ("scaffold", "control") for a in range(1, A + 1)]
y = np.array([[rows[0]["outcomes"] for rows in arms["scaffold"]]]
             + [[rows[a]["outcomes"] for rows in arms[arm]] for arm in ("scaffold", "control") for a in range(1, A + 1)])
pairs = ([(f"scaffold {a}", f"control {a}") for a in range(1, A + 1)]
         + [(f"scaffold {A}", "before"), (f"control {A}", "before")])
scaf_fit = fit(y, names, pairs)
sc = {(c["a"], c["b"]): c for c in scaf_fit["contrasts"]}
pop = {n: scaf_fit["conditions"][n]["population"] for n in names}
rows = []
for a in range(A + 1):
    s_rows = [r[a] for r in arms["scaffold"]]
    errs = [r["correction_hand_error_mm"] for r in s_rows if r["correction_hand_error_mm"] is not None]
    rows.append({"attempt": a, "joints held": None if a == 0 else list(SCHEDULE[a - 1]),
                 "corrections made": sum(r["corrections"] for r in s_rows),
                 "failures the teacher cannot show": sum(r["not_correctable"] for r in s_rows),
                 "corrections learned (= control demos)": sum(r["learned"] for r in s_rows),
                 "control demos": sum(r["demos_added"] for r in (x[a] for x in arms["control"])),
                 "mean hand deviation (mm)": round(float(np.mean(errs)), 1) if errs else None,
                 "scaffold": interval(pop["before" if a == 0 else f"scaffold {a}"]),
                 "control": interval(pop["before" if a == 0 else f"control {a}"]),
                 "scaffold - control": "" if a == 0 else interval(sc[(f"scaffold {a}", f"control {a}")]),
                 "sessions s/c better": "" if a == 0 else
                 f"{sc[(f'scaffold {a}', f'control {a}')]['sessions_a_better']}/"
                 f"{sc[(f'scaffold {a}', f'control {a}')]['sessions_b_better']}"})
scaf_table = pd.DataFrame(rows)
display(scaf_table)

fig, ax = plt.subplots(figsize=(9, 4))
att = np.arange(A + 1)
for arm, color, ls in (("scaffold", "C2", "-"), ("control", "C4", "--")):
    per = np.array([[r[a]["success_rate"] for a in att] for r in arms[arm]])   # (session, attempt)
    ax.plot(att, per.T, ls, color=color, lw=0.7, alpha=0.35)
    p = [pop["before" if a == 0 else f"{arm} {a}"] for a in att]
    ax.plot(att, [x["mean"] for x in p], "o" + ls, color=color, lw=2, label=f"{arm} (population, 94% HDI)")
    ax.fill_between(att, [x["hdi94"][0] for x in p], [x["hdi94"][1] for x in p], color=color, alpha=0.15)
ax.set_xticks(att, ["observed only"] + [f"{a}: joints {list(j)}" for a, j in enumerate(SCHEDULE, 1)], rotation=20,
              fontsize=8)
ax.set_ylabel("test success")
ax.set_ylim(-0.02, 1.02)
ax.grid(alpha=0.3)
ax.legend(fontsize=8)
ax.set_title(f"scaffold vs the same number of observed demos in the same situations ({S} sessions x {M})")
plt.tight_layout()
plt.show()
scaf_fig = fig

last = sc[(f"scaffold {A}", f"control {A}")]
studies.headline("scaffold_before", pop["before"]["mean"], fmt=".2f", ci=pop["before"]["hdi94"], scope=SCOPE,
                 description="naive, 3 observed demos, before scaffolding (population, 94% HDI)")
studies.headline("scaffold_last", pop[f"scaffold {A}"]["mean"], fmt=".2f", ci=pop[f"scaffold {A}"]["hdi94"],
                 scope=SCOPE, description="after the faded scaffold (robot alone at the last attempt)")
studies.headline("control_last", pop[f"control {A}"]["mean"], fmt=".2f", ci=pop[f"control {A}"]["hdi94"],
                 scope=SCOPE, description="control: as many observed demos in the same situations, last attempt")
studies.headline("scaffold_minus_control", last["mean"], fmt="+.2f", ci=last["hdi94"], scope=SCOPE,
                 description="scaffold - control at the last attempt (population success difference)")
studies.headline("scaffold_learned", int(scaf_table["corrections learned (= control demos)"].sum()), fmt="d",
                 scope=SCOPE, description=f"corrections learned of {int(scaf_table['corrections made'].sum())} made")
studies.headline("teaching_runtime", run_s, fmt=".0f", unit="s", description=f"runs of this study on {JOBS} workers")
studies.headline("teaching_fit_time", sum(FIT_S), fmt=".0f", unit="s",
                 description=f"{len(FIT_S)} fits of the success model (NUTS)")

# %% [markdown]
# **Conclusion** (sentences built from the numbers above by the rules stated at the top). Where the
# scaffold's advantage first appears matters: at attempt 1 both arms learn the teacher's own motion
# (all four joints held), recorded exactly through the encoders or through the orientation sensors,
# so an advantage that is already there says "motion recorded in the robot's own joints helps", not
# "the fading support helps".

# %%
fits_ok = {t: curve_fits[t]["diagnostics"]["converged"] for t in TEACHERS} | {"scaffold": scaf_fit["diagnostics"]
                                                                                ["converged"]}
teach = {(t, p): conclude(contrasts[(t, f"{p} n={N_MAX}", f"{p} n=1")], curve_fits[t]["diagnostics"])
         for t in TEACHERS for p in PRIORS}
prior = {t: conclude(contrasts[(t, f"alpha n={N_MAX}", f"none n={N_MAX}")], curve_fits[t]["diagnostics"])
         for t in TEACHERS}
corr = conclude(last, scaf_fit["diagnostics"])
SAY = {"better": "helps", "worse": "hurts", "undetermined": "is undetermined (HDI contains 0)",
       "not converged": "gives no conclusion (the fit did not converge)"}
CORR = {"better": "help beyond the same number of ordinary demonstrations",
        "worse": "do worse than the same number of ordinary demonstrations",
        "undetermined": "are not distinguishable from the same number of ordinary demonstrations",
        "not converged": "give no conclusion (the fit did not converge)"}
lines = [f"- Teaching from 1 to {N_MAX} demos, {t}, priors={p}: {SAY[v]} "
         f"({interval(contrasts[(t, f'{p} n={N_MAX}', f'{p} n=1')])})." for (t, p), v in teach.items()]
lines += [f"- Eq. 3 priors at {N_MAX} demos, {t}: {SAY[v]} "
          f"({interval(contrasts[(t, f'alpha n={N_MAX}', f'none n={N_MAX}')])})." for t, v in prior.items()]
lines.append(f"- Kinesthetic corrections {CORR[corr]}: at the last attempt scaffold {interval(pop[f'scaffold {A}'])}, "
             f"control {interval(pop[f'control {A}'])}, difference {interval(last)}.")
# where the scaffold's advantage first shows: at attempt 1 both arms learn the teacher's own motion, read
# through the encoders (scaffold) or the orientation sensors (control), so a gap born there is one of
# how the motion is recorded, not of the fading support
first = next((a for a in range(1, A + 1)
              if conclude(sc[(f"scaffold {a}", f"control {a}")], scaf_fit["diagnostics"]) == "better"), None)
if first is not None:
    lines.append(f"- The scaffold's advantage first shows at attempt {first}"
                 + (" (all four joints held: the teacher's own motion on both arms, recorded by the encoders "
                    "against the orientation sensors)." if first == 1 else "."))
print("\n".join(lines))
print("fits converged:", fits_ok)

# %%
studies.verdict(
    question="Does incremental teaching raise success, and do kinesthetic corrections beat as many plain demos?",
    sentence=(f"Over {S} evaluation sessions, naive success after {N_MAX} demos is "
              f"{interval(curve_fits['naive']['conditions'][f'none n={N_MAX}']['population'])} without priors "
              f"(expert {interval(curve_fits['expert']['conditions'][f'none n={N_MAX}']['population'])}); "
              f"kinesthetic corrections {CORR[corr]} (scaffold - control at the last attempt {interval(last)})."),
    key_figure=scaf_fig,
    key_numbers=[f"curve_naive_none_n{N_MAX}", f"curve_expert_none_n{N_MAX}",
                 "scaffold_last", "scaffold_minus_control"])
