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
# # Against today's methods: TP-GMM, ProMPs and DMPs beside the paper's method with cues
#
# **Question.** The other studies compare the paper's method with itself (with and without cues). A
# researcher choosing a method today asks: against what the field uses now? Task-parameterized GMMs
# (Calinon 2016, the successor of the paper's per-frame GMMs), probabilistic movement primitives
# (Paraschos et al. 2013) and dynamic movement primitives (Ijspeert et al. 2013) use no social cues.
# For which teachers does the paper's method with its cues (model (d)) succeed more often in new
# situations than each of them, and does the same cue scale help TP-GMM?
#
# **Protocol.** One paired `cuebench experiment` per teacher
# (`cuebench.sim.loop.peer_experiments`, derived data built before this study): every method learns
# from the same 5 demonstrations of a session and is tested in the same new situations, with the
# same IK, servo, physics and success rule. Methods: the paper's method without cues (`none`) and
# with the default cue model (`bayes`, model (d)); `tpgmm` and `tpgmm-bayes` (TP-GMM/GMR, and with
# model (d)'s covariance scale on its frames); `promp` (contextual ProMP), `promp-via` (ProMP
# conditioned on via-points whose objects, times and offsets are learned from the demonstrations),
# `dmp` (two DMP segments with learned goals); and `promp-oracle`, the ProMP told which object
# matters at which event. The oracle is given what the cues exist to reveal, so it is an **upper
# bound, never a peer**. The peers' hyperparameters were chosen on development sessions
# (`cuebench.sim.loop.protocol`, `cuebench.sim.loop.primitive_tuning`). Teachers: the naive preset
# (near-copies 3 mm apart); naive near-copies with spread 2 mm, 1 cm and 3 cm; `graded`;
# `different`; `expert`. Evaluation sessions `0..n-1` of `EVALUATION_BASE_SEED` for every teacher
# (never the development sessions); a session's test situations come from its seed alone, so all
# teachers are tested in the same situations.
#
# **Two sizes of the same code.** `make report` runs the *small* size (5 sessions x 4 situations per
# cell), which fits the report's 15 minutes beside the other studies; `make report-full`
# (`CUEBENCH_FULL=1`) runs the *full* size (10 sessions x 10 situations per cell). Each size is its
# own derived file. The size that ran is printed below and stated in the verdict.
#
# **Analysis.** One hierarchical success model (`cuebench.models.success_analysis.success.fit_success`) per teacher,
# one condition per method, the session and situation effects shared by its methods (paired).
# Population success in a new session (Bayesian bootstrap over sessions) with 94% HDIs; R-hat, ESS
# and divergences reported, a failing fit refitted with 2x then 4x the draws, one that still fails
# gives no verdict. **Novelty** of a test situation: its distance from the nearest demonstrated
# situation of its session (`cuebench.sim.loop.experiment.novelty`), binned and pooled over the
# teachers per method, with 94% intervals from a bootstrap over sessions within each teacher.
#
# **Rule, fixed before the data** (`cuebench.sim.workbench.peers.contrast_effect`, the rule of study
# 08): for a contrast $p_a - p_b$ of population success, $a$ is *better* (helps) when its 94% HDI
# lies above 0, *worse* (hurts) when it lies below 0, and *unclear* otherwise. Contrasts: `bayes`
# against every peer and against `none`, and `tpgmm-bayes` against `tpgmm`. The verdict counts,
# per peer, the teachers where the paper's method with cues is better, worse or unclear. The key
# numbers on the front page are the naive preset's (the paper's case for the cues) against
# `promp-via`, the peer that needs no cue to find its via-points' objects, and the cue gain on TP-GMM.

# %%
# needs: experiment_peers  (derived data in data/processed this study reads; the report builds it first)
import json
import time

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from cuebench.sim.loop import peer_experiments as pe
from cuebench.sim.workbench import peers, studies
from cuebench.sim.workbench.where_cues import novelty_table, pooled_novelty
from IPython.display import display

studies.start("10_peers")
ds = pe.load()
SIZE, S, M = ds.attrs["size"], int(ds.attrs["n_sessions"]), int(ds.attrs["n_situations"])
BASE = studies.seed(int(ds.attrs["base_seed"]), name="evaluation base seed")
TEACHERS = [str(t) for t in ds["teacher"].values]
NOT_RUN = json.loads(ds.attrs["not_run_json"])
METHODS = list(peers.METHODS)
DRAWS = 1000
print(f"size: {SIZE} ({S} sessions x {M} situations per teacher and method; {ds.attrs['demos']} demonstrations); "
      f"teachers {', '.join(TEACHERS)}")
for t, why in NOT_RUN.items():
    print(f"NOT RUN {t}: {why}")

# %% [markdown]
# ## Cost of the experiment, and what the full size costs

# %%
costs = pd.DataFrame(json.loads(ds.attrs["teachers_json"])).T
display(costs)
n_prep, n_episodes = len(TEACHERS) * S, len(TEACHERS) * S * M * len(METHODS)
prep_cpu = costs["preparation_cpu_s"].astype(float).sum() / n_prep
episode_cpu = costs["episodes_cpu_s"].astype(float).sum() / n_episodes
full = pe.SIZES["full"]
full_cpu = len(pe.TEACHERS) * full["n_sessions"] * (prep_cpu + len(METHODS) * full["n_situations"] * episode_cpu)
print(f"{n_prep} session preparations, {n_episodes} episodes: CPU per preparation {prep_cpu:.2f} s, per episode "
      f"{episode_cpu:.3f} s; the full size would take about {full_cpu:.0f} CPU-s ({full_cpu / 2:.0f} s on 2 idle cores)")
_ = studies.headline("preparation_cpu_per_session", prep_cpu, fmt=".2f", unit="s",
                     description="CPU time per session preparation (demonstrations, cues, every method's fit)")
_ = studies.headline("cpu_per_episode", episode_cpu, fmt=".3f", unit="s", description="CPU time per episode")
_ = studies.headline("full_size_cpu", full_cpu, fmt=".0f", unit="s",
                     description="estimated CPU time of the full-size experiment (make report-full)")

# %% [markdown]
# ## Fits (one per teacher)

# %%
t0 = time.perf_counter()
fits = {t: peers.fit_teacher(pe.teacher_run(ds, t), t, METHODS, draws=DRAWS, seed=BASE + k)
        for k, t in enumerate(TEACHERS)}
print(f"fits: {time.perf_counter() - t0:.0f} s")
display(pd.DataFrame({t: f["diagnostics"] for t, f in fits.items()}).T)
unconverged = [t for t, f in fits.items() if not f["diagnostics"]["converged"]]
for t in unconverged:
    print(f"the {t} fit did NOT converge (R-hat, ESS or divergences): its verdicts read 'unconverged'")
rates = pd.concat([f["rates"] for f in fits.values()], ignore_index=True)
contrasts = pd.concat([f["contrasts"] for f in fits.values()], ignore_index=True)

# %% [markdown]
# ## Population success, method x teacher

# %%
STYLE = {"none": ("#888888", "o"), "bayes": ("#d62728", "o"), "tpgmm": ("#1f77b4", "s"),
         "tpgmm-bayes": ("#17becf", "s"), "promp": ("#2ca02c", "^"), "promp-via": ("#bcbd22", "^"),
         "dmp": ("#9467bd", "D"), "promp-oracle": ("#000000", "v")}
LABEL = {"none": "paper, no cues", "bayes": "paper + cues (d)", "promp-oracle": "promp-oracle (upper bound)"}
fig, ax = plt.subplots(figsize=(10.5, 4.4))
x = np.arange(len(TEACHERS))
for i, m in enumerate(METHODS):
    r = rates[rates["method"] == m].set_index("teacher").loc[TEACHERS]
    colour, marker = STYLE[m]
    oracle = m == peers.UPPER_BOUND
    ax.errorbar(x + (i - 3.5) * 0.1, r["mean"], yerr=[r["mean"] - r["low"], r["high"] - r["mean"]], fmt=marker,
                color=colour, mfc="white" if oracle else colour, capsize=2, lw=1, ls="none", label=LABEL.get(m, m))
ax.set_xticks(x, TEACHERS)
ax.set_xlabel("teacher (naive: near-copies 3 mm apart; 2 mm, 1 cm, 3 cm: naive near-copies of that spread)")
ax.set_ylim(-0.02, 1.02)
ax.set_ylabel("population success (94% HDI)")
ax.set_title(f"success in new situations ({SIZE} size: {S} sessions x {M} situations per point)")
ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8)
plt.tight_layout()
studies.savefig(fig, "peers")
plt.show()
display(peers.interval_grid(rates))

# %%
scope = f"{S} sessions ({SIZE} size)"
for _, r in rates.iterrows():
    _ = studies.headline(f"success_{r['teacher'].replace(' ', '')}_{r['method'].replace('-', '')}", r["mean"],
                         fmt=".2f", ci=(r["low"], r["high"]), scope=scope,
                         description=f"population success, teacher {r['teacher']}, {r['method']}")
for _, r in contrasts.iterrows():
    a, b, t = r["a"].replace("-", ""), r["b"].replace("-", ""), r["teacher"].replace(" ", "")
    _ = studies.headline(f"{a}_minus_{b}_{t}", r["mean"], fmt="+.2f", ci=(r["low"], r["high"]), scope=scope,
                         description=f"p({r['a']}) - p({r['b']}), teacher {r['teacher']}")

# %% [markdown]
# ## Contrasts (the rule above)

# %%
display(contrasts.pivot(index=["a", "b"], columns="teacher", values="effect")[TEACHERS])
display(contrasts.round(3))
display(peers.effect_counts(contrasts))

# %% [markdown]
# ## Success against novelty, per method (pooled over the teachers)

# %%
NOVELTY_EDGES = (0.0, 0.04, 0.07, 0.10, 0.14, np.inf)
pooled = pooled_novelty({"peers": {t: pe.teacher_run(ds, t) for t in TEACHERS}}, METHODS)
nov = novelty_table(pooled, NOVELTY_EDGES, seed=BASE)
display(nov.round(3))
fig_nov, ax = plt.subplots(figsize=(8.5, 4))
bins = list(dict.fromkeys(nov["bin"]))
for i, m in enumerate(METHODS):
    r = nov[nov["method"] == m].set_index("bin").reindex(bins)
    colour, marker = STYLE[m]
    ax.errorbar(np.arange(len(bins)) + (i - 3.5) * 0.06, r["rate"], yerr=[r["rate"] - r["low"], r["high"] - r["rate"]],
                fmt=marker + "-", color=colour, mfc="white" if m == peers.UPPER_BOUND else colour, capsize=2, lw=1,
                label=LABEL.get(m, m))
ax.set_xticks(np.arange(len(bins)), bins)
ax.set_xlabel("distance of the test situation from the nearest demonstrated one")
ax.set_ylabel("success (94% session bootstrap)")
ax.set_ylim(-0.02, 1.02)
ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8)
plt.tight_layout()
studies.savefig(fig_nov, "novelty")
plt.show()

# %% [markdown]
# ## Conclusions (computed with the rule stated above)

# %%
sentence = peers.verdict_sentence(contrasts, SIZE, S, M, not_run=list(NOT_RUN))
print(sentence)
_ = studies.verdict(
    question="For which teachers does the paper's method with cues beat TP-GMM, ProMPs and DMPs, "
             "and do the cues help TP-GMM?",
    sentence=sentence, key_figure="peers",
    key_numbers=["success_naive_bayes", "success_naive_prompvia", "bayes_minus_prompvia_naive",
                 "tpgmmbayes_minus_tpgmm_naive"])
