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
# # Where cues help: teacher spread, cue reliability and novelty
#
# **Question.** The paper's naive users gave demonstrations "too similar or too different"; the
# social cues (gaze, speech) are meant to tell the robot which object matters when the
# cross-situational statistics cannot. Over a population of teachers: at which spread of the
# demonstrated situations do the cues raise success in new situations, does that hold for the
# inconsistent (`different`) and the incremental (`graded`) teacher, and does the cue strength
# that model (d) learned from expert sessions still help when the new teacher's cues are less
# reliable than the experts' -- or hurt, when the cues are no better than chance? And does a third
# cue, the teacher pointing with its free hand, add to gaze and speech?
#
# **Protocol.** `cuebench experiment` (paired: within a session `none`, `alpha` (Eq. 3, alpha 0.5)
# and `bayes` (model (d)) learn from the same 5 demonstrations and are tested in the same new
# situations) on evaluation sessions. Two curves, each on sessions of its own base seed:
#
# * **spread**: near-copies of one random situation with x, y spread S (yaws S / 0.1 m rad) for
#   S = 2, 5, 10, 20, 30 mm (asked; the reachable annulus shrinks 20 and 30 mm to about 16 and
#   21 mm), then the `expert` preset (a space-filling design over the reachable table: broad
#   coverage) and the `different` and `graded` presets. Cues drawn per session from
#   each profile's population (naive population for the near-copies). Not 50 mm: in one of
#   these 10 sessions the teacher could not plan a demonstration of a 50 mm near-copy within
#   the arm's joint ranges (`CuebenchError` from the teacher), so the curve stops at 30 mm.
# * **cue reliability**: the naive preset (near-copies 3 mm apart) with the probability R that the
#   glance and the stress before each event mark the right object and time set to R = 0 (chance),
#   0.5, 0.8, 1 (scripted), no timing jitter. The motion and the situations of a session are the
#   same whatever R (the cues have a stream of their own), so the points are paired.
#
# * **a third cue**: the naive preset, paired within each session: `none`, model (d) learning from
#   gaze and speech (`bayes`), and model (d) learning from gaze, speech and pointing
#   (`bayes+pointing`: the free hand points at the cylinder before the grasp and at the cube
#   before the release; its timing, aim and reliability drawn from a stream of its own, from the
#   naive pointing population). Eq. 3's N-cue product is the joint cue; (d)'s cue-tightness
#   relation for each cue set is calibrated by the same machinery on the same six expert
#   sessions (`cuebench.sim.loop.bayes_priors.ensure_shape_prior(cues=...)`). Sessions of a base
#   seed of their own; `make report` runs 10 sessions x 3 situations, `CUEBENCH_FULL=1` 10 x 10.
#
# **Novelty** of a test situation: its distance from the nearest demonstrated situation of its
# session (cylinder x, y; cube x, y; 0.1 m times the cube yaw), computed from the experiment's
# file (`cuebench.sim.loop.experiment.novelty`), binned, pooled over all runs above.
#
# **Analysis.** One hierarchical success model (`cuebench.models.success_analysis.success.fit_success`) per curve
# with one condition per (point, method): every point of a curve runs on the same session seeds
# and hence the same test situations, so the session and situation effects are shared by all
# points, and a point's three methods share its demonstrations. Population success in a new
# session (the sessions' expected success, Bayesian bootstrap over sessions) with 94% HDIs; R-hat, ESS
# and divergences are reported. A fit that fails them is refitted with 2x, then 4x the draws (the next
# seed each time; `attempts` in the table); one that still fails gives no verdict. The novelty bins
# pool episodes of different runs, which is not the paired grid the
# model needs; their 94% intervals come from a bootstrap over sessions within each run.
#
# **Rule, fixed before the data** (`cuebench.sim.workbench.where_cues.cue_effect`): cues *help* at
# a point when the 94% HDI of p(method) - p(none) lies above 0, *hurt* when it lies below 0, and
# are *unclear* otherwise. The band where cues matter is the set of spreads where `bayes` helps.
# Model (d)'s expert-learned cue strength "still helps" at reliability R when `bayes` helps there,
# and "hurts" when `bayes` hurts.
#
# **Scale and cost.** 12 points x 10 sessions x 3 situations x 3 methods = 1080 episodes and 120
# session preparations (5 demonstrations, cue annotation, learning, model (d)'s factors), plus two
# fits. The cost cell below prints this run's CPU time per session preparation and per episode
# (headlines `preparation_cpu_per_session` and `cpu_per_episode`). Three situations per session
# rather than more because sessions, not situations, are the population unit (the teacher varies
# between sessions), 10 sessions is the least the protocol allows per point, and the report must
# fit in 15 minutes (at four situations it did not). The cue-set comparison adds 10 sessions x 3
# situations x 3 conditions = 90 episodes and 10 session preparations (each session computes the
# three cues once; each condition sees its own), and its fit; `CUEBENCH_FULL=1` runs it at 10 x 10.
# `CUEBENCH_STUDY08_SMOKE=1` shrinks the study to 2 sessions x 1 situation (to
# check that it runs; its numbers mean nothing).

# %%
# needs: speech_detector shape_prior shape_prior_gaze_speech_pointing  (derived data in data/processed this study reads; the report builds it first)
import os
import time

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import write_netcdf
from cuebench.sim.cores import available_cores
from cuebench.sim.loop.experiment import novelty, run_experiment, session_seeds
from cuebench.sim.loop.protocol import DEVELOPMENT_SEEDS, EVALUATION_BASE_SEED, parse_conditions
from cuebench.sim.teacher.demonstrator import NAIVE_SPREAD
from cuebench.sim.workbench import studies
from cuebench.sim.loop.bayes_priors import ensure_shape_prior
from cuebench.sim.loop.peer_experiments import size_name
from cuebench.sim.workbench.where_cues import (
    CUE_SET_SIZES,
    CUE_SETS,
    band,
    cue_set_conditions,
    cue_set_sentence,
    fit_cue_sets,
    fit_curve,
    novelty_table,
    pooled_novelty,
)
from IPython.display import display

studies.start("08_where_cues_help")
SMOKE = os.environ.get("CUEBENCH_STUDY08_SMOKE", "") not in ("", "0")
N_SESSIONS, M, N_DEMOS, DRAWS = (2, 1, 5, 300) if SMOKE else (10, 3, 5, 1000)
JOBS = available_cores()   # the report gives each of its two tasks one core
METHODS = ("none", "alpha", "bayes")
CONDITIONS = parse_conditions(",".join(METHODS), alpha=0.5)
# Offsets from the evaluation base seed, one per curve, so these sessions are not those of the
# main naive/expert experiments (which use EVALUATION_BASE_SEED itself) nor each other's.
SPREAD_SEED = studies.seed(EVALUATION_BASE_SEED + 801, name="spread curve base seed")
RELIABILITY_SEED = studies.seed(EVALUATION_BASE_SEED + 802, name="reliability curve base seed")
CUE_SET_SEED = studies.seed(EVALUATION_BASE_SEED + 803, name="cue set comparison base seed")
for base in (SPREAD_SEED, RELIABILITY_SEED, CUE_SET_SEED):
    assert not set(session_seeds(base, N_SESSIONS)) & set(DEVELOPMENT_SEEDS)
    assert not set(session_seeds(base, N_SESSIONS)) & set(session_seeds(EVALUATION_BASE_SEED, 200))

SPREADS_MM = (2, 5, 10, 20, 30)
SPREAD_POINTS = {f"{s} mm": dict(teacher="naive", spread=s / 1000) for s in SPREADS_MM}
SPREAD_POINTS.update({"expert": dict(teacher="expert"), "different": dict(teacher="different"),
                      "graded": dict(teacher="graded")})
RELIABILITIES = (0.0, 0.5, 0.8, 1.0)
RELIABILITY_POINTS = {f"R={r:g}": dict(teacher="naive", cue_reliability=r) for r in RELIABILITIES}
print(f"{N_SESSIONS} sessions x {M} situations x {len(METHODS)} methods per point; naive near-copies "
      f"{1e3 * NAIVE_SPREAD:g} mm apart in the reliability curve")

# %% [markdown]
# ## The runs

# %%
def run_curve(curve, points, base):
    """One experiment per point; each kept as NetCDF beside the figures (novelty is computed from the files)."""
    runs, cost = {}, []
    for label, kw in points.items():
        try:
            ds = run_experiment(kw["teacher"], N_DEMOS, CONDITIONS, session_seeds(base, N_SESSIONS), M, jobs=JOBS,
                                spread=kw.get("spread"), cue_reliability=kw.get("cue_reliability"))
        except CuebenchError as exc:   # a teacher that cannot demonstrate some session: said, not hidden
            not_run[f"{curve}: {label}"] = str(exc)
            continue
        write_netcdf(ds, studies.figure_dir() / f"{curve}_{label.replace(' ', '').replace('=', '')}.nc")
        runs[label] = ds
        cost.append({"point": label, "preparation (s)": ds.attrs["preparation_s"],
                     "episodes (s)": ds.attrs["episodes_s"], "preparation CPU (s)": ds.attrs["preparation_cpu_s"],
                     "episodes CPU (s)": ds.attrs["episodes_cpu_s"]})
    return runs, pd.DataFrame(cost)


not_run = {}
t0 = time.perf_counter()
spread_runs, spread_cost = run_curve("spread", SPREAD_POINTS, SPREAD_SEED)
reliability_runs, reliability_cost = run_curve("reliability", RELIABILITY_POINTS, RELIABILITY_SEED)
t_runs = time.perf_counter() - t0
for point, why in not_run.items():
    print(f"NOT RUN {point}: {why}")
spread_order = [p for p in SPREAD_POINTS if p in spread_runs]
reliability_order = [p for p in RELIABILITY_POINTS if p in reliability_runs]
cost = pd.concat([spread_cost, reliability_cost], ignore_index=True)
n_prep = len(cost) * N_SESSIONS
n_episodes = len(cost) * N_SESSIONS * M * len(METHODS)
prep_cpu = cost["preparation CPU (s)"].sum() / n_prep
episode_cpu = cost["episodes CPU (s)"].sum() / n_episodes
print(f"runs: {t_runs:.0f} s wall for {n_prep} session preparations and {n_episodes} episodes on {JOBS} workers; "
      f"CPU per session preparation {prep_cpu:.2f} s, per episode {episode_cpu:.3f} s")
print(f"CPU-bound estimate of the runs on {JOBS} idle cores: {(prep_cpu * n_prep + episode_cpu * n_episodes) / JOBS:.0f} s")
display(cost.round(2))
_ = studies.headline("preparation_cpu_per_session", prep_cpu, fmt=".2f", unit="s",
                     description="CPU time per session preparation (demonstrations, cues, learning, (d)'s factors)")
_ = studies.headline("cpu_per_episode", episode_cpu, fmt=".3f", unit="s", description="CPU time per episode")

# %% [markdown]
# ## Fits (one per curve)

# %%
t0 = time.perf_counter()
fits = {"spread": fit_curve(spread_runs, METHODS, draws=DRAWS, seed=SPREAD_SEED),
        "reliability": fit_curve(reliability_runs, METHODS, draws=DRAWS, seed=RELIABILITY_SEED)}
t_fits = time.perf_counter() - t0
diag = pd.DataFrame({k: f["diagnostics"] for k, f in fits.items()}).T
print(f"fits: {t_fits:.0f} s")
display(diag)
for k, f in fits.items():
    if not f["diagnostics"]["converged"]:
        print(f"the {k} curve's fit did NOT converge (R-hat, ESS or divergences): its verdicts read 'unconverged'")

# %% [markdown]
# ## Success against the teacher's spread

# %%
def curve_plot(ax, rates, order, title):
    x = np.arange(len(order))
    for i, m in enumerate(METHODS):
        r = rates[rates["method"] == m].set_index("point").loc[order]
        ax.errorbar(x + (i - 1) * 0.12, r["mean"], yerr=[r["mean"] - r["low"], r["high"] - r["mean"]], fmt="o-",
                    capsize=3, label=m)
    ax.set_xticks(x, order, rotation=30)
    ax.set_ylim(0, 1)
    ax.set_ylabel("population success (94% HDI)")
    ax.set_title(title)
    ax.legend()


fig_spread, ax = plt.subplots(figsize=(8.5, 4))
curve_plot(ax, fits["spread"]["rates"], spread_order,
           f"success against the teacher's spread ({N_SESSIONS} sessions x {M} situations per point)")
plt.tight_layout()
studies.savefig(fig_spread, "spread")
plt.show()
display(fits["spread"]["rates"].round(3))
display(fits["spread"]["contrasts"].round(3))

# %% [markdown]
# ## Success against the cue reliability (naive near-copies)

# %%
fig_rel, ax = plt.subplots(figsize=(6.5, 4))
curve_plot(ax, fits["reliability"]["rates"], reliability_order,
           "success against cue reliability R (0 = chance, 1 = scripted)")
plt.tight_layout()
studies.savefig(fig_rel, "reliability")
plt.show()
display(fits["reliability"]["rates"].round(3))
display(fits["reliability"]["contrasts"].round(3))

# %% [markdown]
# ## Success against novelty (pooled over every run above)

# %%
pooled = pooled_novelty({"spread": spread_runs, "reliability": reliability_runs}, METHODS)
NOVELTY_EDGES = (0.0, 0.04, 0.07, 0.10, 0.14, np.inf)
nov_table = novelty_table(pooled, NOVELTY_EDGES, seed=SPREAD_SEED)
display(nov_table.round(3))
fig_nov, ax = plt.subplots(figsize=(6.5, 4))
bins = list(dict.fromkeys(nov_table["bin"]))
for i, m in enumerate(METHODS):
    r = nov_table[nov_table["method"] == m].set_index("bin").reindex(bins)
    ax.errorbar(np.arange(len(bins)) + (i - 1) * 0.1, r["rate"], yerr=[r["rate"] - r["low"], r["high"] - r["rate"]],
                fmt="o-", capsize=3, label=m)
ax.set_xticks(np.arange(len(bins)), bins)
ax.set_xlabel("distance of the test situation from the nearest demonstrated one")
ax.set_ylabel("success (94% session bootstrap)")
ax.set_ylim(0, 1)
ax.legend()
plt.tight_layout()
studies.savefig(fig_nov, "novelty")
plt.show()

# %% [markdown]
# ## Does pointing add to gaze and speech? (naive teacher, paired within each session)

# %%
SIZE = CUE_SET_SIZES["small"] if SMOKE else CUE_SET_SIZES[size_name()]
N_CS, M_CS = (2, 1) if SMOKE else (SIZE["n_sessions"], SIZE["n_situations"])
t0 = time.perf_counter()
for name, names in CUE_SETS.items():   # each cue set's (d) calibration, on the same expert sessions
    prior = ensure_shape_prior(cues=names)
    print(f"{name}: model (d) with {', '.join(names)}: b_new {prior.summary['b_new_mean']:.2f} "
          f"(sd {prior.summary['b_new_sd']:.2f})")
cue_set_run = run_experiment("naive", N_DEMOS, cue_set_conditions(), session_seeds(CUE_SET_SEED, N_CS), M_CS,
                             jobs=JOBS)
write_netcdf(cue_set_run, studies.figure_dir() / "cue_sets.nc")
cue_set_fit = fit_cue_sets(cue_set_run, draws=DRAWS, seed=CUE_SET_SEED)
print(f"cue sets: {N_CS} sessions x {M_CS} situations x {cue_set_run.sizes['condition']} conditions, "
      f"{time.perf_counter() - t0:.0f} s")
display(pd.DataFrame([cue_set_fit["diagnostics"]]))
display(cue_set_fit["rates"].round(3))
display(cue_set_fit["contrasts"].round(3))
cue_set_verdict = cue_set_sentence(cue_set_fit, N_CS, M_CS)
print(cue_set_verdict)
cs_rates = cue_set_fit["rates"].set_index("condition")
for n in cs_rates.index:
    r = cs_rates.loc[n]
    _ = studies.headline(f"cue_sets_{n.replace('+', '_')}", r["mean"], fmt=".2f", ci=(r["low"], r["high"]),
                         scope=f"{N_CS} sessions x {M_CS} situations", description=f"population success, naive, {n}")
THIRD_CONTRAST = " - ".join(reversed(list(CUE_SETS)))    # "bayes+pointing - bayes"
third = cue_set_fit["contrasts"].set_index("contrast").loc[THIRD_CONTRAST]
_ = studies.headline("pointing_adds", third["mean"], fmt="+.2f", ci=(third["low"], third["high"]),
                     scope=f"{N_CS} sessions x {M_CS} situations", description=f"p({THIRD_CONTRAST}), naive")

# %% [markdown]
# ## Conclusions (computed with the rule stated above)

# %%
sc, rc = fits["spread"]["contrasts"], fits["reliability"]["contrasts"]


def effects(contrasts, order, method):
    return contrasts[contrasts["method"] == method].set_index("point").loc[order]


bayes_spread = effects(sc, spread_order, "bayes")
alpha_spread = effects(sc, spread_order, "alpha")
bayes_rel = effects(rc, reliability_order, "bayes")
helps_at = band(spread_order, bayes_spread["effect"])
hurts_at = band(spread_order, bayes_spread["effect"], "hurts")
alpha_helps_at = band(spread_order, alpha_spread["effect"])
rel_helps = band(reliability_order, bayes_rel["effect"])
rel_hurts = band(reliability_order, bayes_rel["effect"], "hurts")
display(pd.DataFrame({"bayes - none": bayes_spread["effect"], "alpha - none": alpha_spread["effect"]}))
display(pd.DataFrame({"bayes - none": bayes_rel["effect"]}))

rates = fits["spread"]["rates"].set_index(["point", "method"])
for p, m in (("2 mm", "none"), ("2 mm", "bayes"), ("expert", "none"), ("expert", "bayes")):
    if p not in spread_order:
        continue
    r = rates.loc[(p, m)]
    _ = studies.headline(f"success_{p.replace(' ', '')}_{m}", r["mean"], fmt=".2f", ci=(r["low"], r["high"]),
                     scope=f"{N_SESSIONS} sessions", description=f"population success, teacher {p}, {m}")
for p in ("2 mm", "different"):
    if p not in spread_order:
        continue
    r = bayes_spread.loc[p]
    _ = studies.headline(f"bayes_minus_none_{p.replace(' ', '')}", r["mean"], fmt="+.2f", ci=(r["low"], r["high"]),
                     scope=f"{N_SESSIONS} sessions", description=f"p(bayes) - p(none), teacher {p}")
for p in ("R=0", "R=1"):
    if p not in reliability_order:
        continue
    r = bayes_rel.loc[p]
    _ = studies.headline(f"bayes_minus_none_{p.replace('=', '')}", r["mean"], fmt="+.2f", ci=(r["low"], r["high"]),
                     scope=f"{N_SESSIONS} sessions", description=f"p(bayes) - p(none), naive near-copies, {p}")


def listed(points):
    return ", ".join(points) if points else "no point"


d2, dx, d0, d1 = bayes_spread.loc["2 mm"], bayes_spread.loc["expert"], bayes_rel.loc["R=0"], bayes_rel.loc["R=1"]
unconverged = [k for k, f in fits.items() if not f["diagnostics"]["converged"]]
# An unconverged curve's bands are empty because its verdicts read "unconverged": say so, not "at no point".
spread_bands = (f"by the HDI rule (d)'s cues help at {listed(helps_at)}, hurt at {listed(hurts_at)}; Eq. 3 helps "
                f"at {listed(alpha_helps_at)}" if "spread" not in unconverged else "no band by the HDI rule")
rel_bands = (f"(d)'s expert-learned cue strength helps at {listed(rel_helps)}, hurts at {listed(rel_hurts)}"
             if "reliability" not in unconverged else "no verdict on (d)'s expert-learned cue strength")
sentence = (f"bayes - none is {d2['mean']:+.2f} [{d2['low']:+.2f}, {d2['high']:+.2f}] at 2 mm and "
            f"{dx['mean']:+.2f} for the expert; {spread_bands}. On naive near-copies {rel_bands} "
            f"({d0['mean']:+.2f} at R=0, {d1['mean']:+.2f} at R=1).")
if not_run:
    sentence = f"Not run (teacher could not demonstrate): {', '.join(not_run)}. " + sentence
if unconverged:
    sentence = f"The {' and '.join(unconverged)} fit did not converge: no verdict there. " + sentence
third_clause = (f" Pointing + gaze + speech vs gaze + speech for (d): {third['mean']:+.2f} "
                f"[{third['low']:+.2f}, {third['high']:+.2f}].")
if len(sentence + third_clause) <= 400:   # the front page takes one sentence of at most 400 characters
    sentence += third_clause
print(sentence)
print(cue_set_verdict)
_ = studies.verdict(
    question="At which teacher spread and cue reliability do gaze and speech cues raise success in new situations?",
    sentence=sentence, key_figure="spread",
    key_numbers=["bayes_minus_none_2mm", "bayes_minus_none_R0", "bayes_minus_none_R1", "pointing_adds"])
