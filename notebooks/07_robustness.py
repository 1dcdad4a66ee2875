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
# # Robustness of the working cue model: wrong cues, noisy sensors, the window W, the pitch tracker
#
# **Question.** The default cue model (d) lifts a naive teacher's success well above no cues
# (study 06). What does it do when the teacher's cues are wrong, when the sensors are noisier or
# cleaner, when the speech window W of Table III changes, or when the pitch tracker errs? Is it ever
# worse than ignoring the cues? And which cue carries its effect?
#
# **Setting.** `cuebench.sim.loop.robustness`: one paired `cuebench experiment` per (variant, teacher)
# on evaluation sessions (never the development sessions the constants were tuned on), naive and
# graded teachers, 5 demonstrations. Conditions: `none` (no cue), `alpha-tuned` (Eq. 3 at the tuned
# alpha), `bayes` (model (d)), and (d) with one cue only (`bayes-gaze`, `bayes-speech`: the other cue
# the constant 1, the joint cue's neutral element). A variant changes one thing from the default
# session:
#
# - a **cue fault**, a property of the session seen by every condition (`--cue-fault`):
#   `swap-gaze` (the teacher looks at the other object before each event), `swap-speech` (the
#   stress on "take" and "put it" instead of "this" and "there"), `shift` (both cue traces late by
#   half the demonstration, the teacher-side twin of `bayes-placebo`), `gaze-off` (saliency uniform),
#   `speech-off` (no stress);
# - **sensor noise** x0.5 and x2.5 (the orientation sensors; this changes the demonstrations'
#   motion too, so those variants have their own `none`);
# - the **speech window** W = 0.2 s and 1 s (the paper's is 0.5 s);
# - the **pitch tracker**: its track corrupted before the HMMs, 3 semitones of jitter on every
#   voiced frame, or octave errors on 20% of them.
#
# Every other variant changes cue traces only, so its `none` is exactly the correct-cue session's.
#
# **Rule (fixed before the data, as in studies 04-06).** Per teacher, one hierarchical logistic
# success model (`models/success_analysis/success.py`) over every (variant, condition), with session and
# situation-within-session effects; each condition is contrasted with `none` of its variant, the
# population difference with its 94% HDI: "above" when the HDI lies above 0, "below" when below,
# "not told apart" otherwise; an unconverged fit concludes nothing. A condition *degrades
# gracefully* under a variant when its contrast's mean is >= -0.02 and its HDI's lower end above
# -0.08 (the goal of the issue on wrong cues).

# %%
# needs: experiment_robustness experiment_posterior_value  (derived data in data/processed this study reads; the report builds it first)
import json

import matplotlib.pyplot as plt
import numpy as np
from cuebench.models.success_analysis.success import hdi_rule
from cuebench.sim.loop import robustness
from cuebench.sim.workbench import studies
from IPython.display import Markdown, display

studies.start("07_robustness")
ds, summary = robustness.load()
S, M = ds.sizes["session"], ds.sizes["situation"]
teachers = [str(t) for t in ds["teacher"].values]
variants = [str(v) for v in ds["variant"].values]
groups = json.loads(ds.attrs["groups_json"])
costs = json.loads(ds.attrs["costs_json"])
print(f"size '{ds.attrs['size']}': {len(variants)} variants x {', '.join(teachers)} teachers x "
      f"{ds.sizes['condition']} conditions, {S} evaluation sessions x {M} situations per cell, "
      f"{ds.attrs['demos']} demonstrations; tuned alpha {ds.attrs['tuned_alpha']}, default model "
      f"({ds.attrs['bayes_default']})")
for t, fit in summary.items():
    d = fit["diagnostics"]
    print(f"{t}: success model R-hat max {d['r_hat_max']:.3f}, bulk ESS min {d['ess_bulk_min']:.0f}, "
          f"divergences {d['divergences']}, converged: {d['converged']}")

# %% [markdown]
# ## What it costs
# CPU seconds measured in the worker processes (a busy machine inflates them less than wall time);
# what the other size would cost follows from them.

# %%
prep = sum(c["preparation_cpu_s"] for c in costs.values())
epis = sum(c["episodes_cpu_s"] for c in costs.values())
n_prep = len(costs) * S
n_epis = sum(c["episodes"] for c in costs.values())
per_prep, per_epis = prep / n_prep, epis / n_epis
print(f"{n_prep} session preparations: {per_prep:.2f} CPU s each; {n_epis} episodes: {per_epis:.3f} CPU s each")
for name, size in robustness.SIZES.items():
    n_e = n_epis / (S * M) * size["n_sessions"] * size["n_situations"]
    n_p = len(costs) * size["n_sessions"]
    print(f"size {name} ({size['n_sessions']} sessions x {size['n_situations']} situations): about "
          f"{n_p * per_prep + n_e * per_epis:.0f} CPU s of sessions and episodes")
studies.headline("cpu_per_episode", per_epis, ".3f", unit="s", description="CPU per episode (worker processes)")
studies.headline("cpu_per_session", per_prep, ".2f", unit="s", description="CPU per session preparation")

# %% [markdown]
# ## Contrast to no cues, per variant, condition and teacher

# %%
table = robustness.contrast_table(summary)
table["finding"] = [hdi_rule((lo, hi), conv) for lo, hi, conv in zip(table.hdi_low, table.hdi_high, table.converged)]
table["graceful"] = (table.contrast >= -0.02) & (table.hdi_low > -0.08)
for t in teachers:
    print(f"{t} teacher ({S} sessions x {M} situations)")
    display(table[table.teacher == t].drop(columns=["teacher", "converged"]).round(3).set_index(["variant", "condition"]))

# %%
shown = [str(c) for c in ds["condition"].values if c != "none"]
style = {"alpha-tuned": ("s", "C1"), "bayes": ("o", "C0"), "bayes-gaze": ("^", "C2"), "bayes-speech": ("v", "C4"),
         "bayes-trust": ("D", "C3")}
fig, axes = plt.subplots(1, len(teachers), figsize=(6.2 * len(teachers), 0.42 * len(variants) + 1.8), sharey=True)
y = np.arange(len(variants))[::-1]
for ax, t in zip(np.atleast_1d(axes), teachers):
    sub = table[table.teacher == t].set_index(["variant", "condition"])
    for k, c in enumerate(shown):
        r = sub.xs(c, level="condition").loc[variants]
        off = (k - (len(shown) - 1) / 2) * 0.17
        m, col = style[c]
        ax.errorbar(r.contrast, y + off, xerr=[r.contrast - r.hdi_low, r.hdi_high - r.contrast], fmt=m, color=col,
                    ms=5, lw=1, capsize=2, label=c)
    ax.axvline(0, color="0.3", lw=0.9)
    ax.axvspan(-0.08, -0.02, color="tab:red", alpha=0.08, lw=0, label="graceful rule's margins")
    ax.set_yticks(y, [f"{v}" for v in variants])
    for tick, v in zip(ax.get_yticklabels(), variants):
        tick.set_color({"reference": "k", "cue fault": "tab:red", "sensor noise": "tab:brown",
                        "speech window": "tab:blue", "pitch tracker": "tab:purple"}[groups[v]])
    ax.set_xlabel("population success minus none's (94% HDI)")
    ax.set_title(f"{t} teacher, {ds.attrs['demos']} demos: {S} sessions x {M} situations")
    ax.grid(alpha=0.3, axis="x")
np.atleast_1d(axes)[0].legend(fontsize=8, loc="lower left")
fig.tight_layout()
studies.savefig(fig, "robustness")
plt.show()

# %% [markdown]
# ## Model (t): trust in the cues learned per session
# In the full size only (`make report-full`): `bayes-trust` weighs (d)'s factor by the posterior
# probability `w` that the session's cues agree with its own envelope, `w F_d + (1 - w)`. It is not the
# default: on development sessions it fails the graceful rule under some fault or gives up (d)'s gain
# with correct cues (the constants' record in `cuebench.sim.loop.protocol`).

# %%
has_trust = "bayes-trust" in shown
if has_trust:
    trust = table[table.condition == "bayes-trust"].set_index(["teacher", "variant"])
    dd = table[table.condition == "bayes"].set_index(["teacher", "variant"])
    side = trust[["contrast", "hdi_low", "hdi_high", "graceful"]].join(
        dd[["contrast", "hdi_low", "hdi_high", "graceful"]], lsuffix=" (t)", rsuffix=" (d)")
    cue_faults = [v for v in variants if groups[v] == "cue fault"]
    display(side.loc[[(t, v) for t in teachers for v in ["correct cues"] + cue_faults]].round(3))
    perturbed = trust.drop(index="correct cues", level="variant")
    studies.headline("trust_cells_not_graceful", int((~perturbed.graceful).sum()), "d",
                     description=f"variants x teachers where bayes-trust misses the graceful rule, of {len(perturbed)}")
else:
    print("model (t) runs in the full size only (CUEBENCH_FULL=1, make report-full)")

# %% [markdown]
# ## When the posterior pays
# `cuebench.sim.loop.posterior_value`: (d) (`bayes`, the posterior predictive factor `E[exp(2 b cbar)]`)
# against `bayes-point` (`exp(2 E[b] cbar)`), with the cue strength calibrated on the first 1, 2, 3 or 6
# expert sessions, on the same evaluation sessions, with correct cues and under the faults. By Jensen's
# inequality the posterior's factor is the looser where the cues point, by `log_ratio` (mean log ratio
# of the two factors where the joint cue exceeds 0.5): the fewer calibration sessions, the wider `b` and
# the looser. **Rule (fixed before the numbers, `posterior_value.RULE`)**: per (teacher, fault,
# calibration size), one hierarchical success fit per teacher; bayes - bayes-point's 94% HDI above 0:
# the posterior pays; below: it costs; otherwise no measurable difference; an unconverged fit concludes
# nothing. The small size (`make report`) runs 1 and 6 calibration sessions, correct cues and swapped
# gaze; the full size every calibration size and fault. This belongs here rather than in study 05:
# study 05 asks how well each model predicts held-out demonstrations, this asks what the posterior's
# width does to reproduction under the faults, with this study's success model and fault sessions.

# %%
from cuebench.sim.loop import posterior_value  # noqa: E402

pv_ds, pv_summary = posterior_value.load()
pv = posterior_value.verdicts(pv_summary, pv_ds)
pv_S, pv_M = pv_ds.sizes["session"], pv_ds.sizes["situation"]
b_new = json.loads(pv_ds.attrs["b_new_json"])
print(f"{pv_S} evaluation sessions x {pv_M} situations per cell; b_new by calibration sessions: "
      + ", ".join(f"{n}: {v['mean']:+.2f} (sd {v['sd']:.2f})" for n, v in b_new.items()))
for t, fit in pv_summary.items():
    d = fit["diagnostics"]
    print(f"{t}: success model R-hat max {d['r_hat_max']:.3f}, converged: {d['converged']}")
display(pv.drop(columns=["converged"]).round(3).set_index(["teacher", "fault", "n_expert"]))
pays, costs = pv[pv.finding == "the posterior pays"], pv[pv.finding == "the posterior costs"]
pv_converged = bool(pv.converged.all())
studies.headline("posterior_pays_cells", len(pays), "d",
                 description=f"(teacher, fault, calibration size) cells where bayes - bayes-point's 94% HDI lies "
                             f"above 0, of {len(pv)}" + ("" if pv_converged else " (success model not converged)"))
studies.headline("posterior_costs_cells", len(costs), "d",
                 description=f"cells where it lies below 0, of {len(pv)}")
for n in sorted(pv.n_expert.unique()):
    sub = pv[(pv.n_expert == n) & (pv.fault == "none")]
    for r in sub.itertuples():
        studies.headline(f"{r.teacher}_posterior_minus_point_n{n}", r.contrast, ".2f", ci=[r.hdi_low, r.hdi_high],
                         description=f"{r.teacher}, correct cues, (d) calibrated on {n} expert session(s): "
                                     "bayes minus bayes-point (population, 94% HDI)")
widest = pv.loc[pv.contrast.abs().idxmax()]
pv_sentence = (f"bayes - bayes-point over {pv_S} sessions x {pv_M} situations: the posterior pays in {len(pays)} and "
               f"costs in {len(costs)} of {len(pv)} (teacher, fault, calibration size) cells; the largest difference "
               f"{widest.contrast:+.2f} [{widest.hdi_low:+.2f}, {widest.hdi_high:+.2f}] ({widest.teacher}, "
               f"{widest.fault}, {widest.n_expert} session(s)); the posterior loosens the cued envelope by "
               f"{np.exp(pv.log_ratio.min()):.2f}x to {np.exp(pv.log_ratio.max()):.2f}x")
display(Markdown(f"- {pv_sentence}."))

# %% [markdown]
# ## Headline numbers and verdict
# Computed from the fits above with the rule stated at the top.

# %%
def row(t, v, c):
    return table[(table.teacher == t) & (table.variant == v) & (table.condition == c)].iloc[0]


faults = [v for v in variants if groups[v] == "cue fault"]
for t in teachers:
    for c in ("bayes", "alpha-tuned", "bayes-gaze", "bayes-speech"):
        r = row(t, "correct cues", c)
        studies.headline(f"{t}_{c.replace('-', '_')}_minus_none", r.contrast, ".2f", ci=[r.hdi_low, r.hdi_high],
                         description=f"{t} teacher, correct cues: {c} minus none (population, 94% HDI)")
    for v in faults:
        r = row(t, v, "bayes")
        studies.headline(f"{t}_bayes_minus_none_{v.replace('-', '_')}", r.contrast, ".2f",
                         ci=[r.hdi_low, r.hdi_high], description=f"{t} teacher, fault {v}: bayes minus none")
bayes = table[table.condition == "bayes"]
converged = all(fit["diagnostics"]["converged"] for fit in summary.values())
# the HDIs' position is read even when a fit misses its checks; the rule's finding then says "not converged"
below = bayes[bayes.hdi_high < 0]
not_graceful = bayes[~bayes.graceful & (bayes.variant != "correct cues")]
worst = bayes.loc[bayes.contrast.idxmin()]
studies.headline("bayes_cells_below_none", len(below), "d",
                 description=f"(variant, teacher) cells where the 94% HDI of bayes minus none lies below 0, of "
                             f"{len(bayes)}" + ("" if converged else " (success model not converged)"))
studies.headline("success_model_converged", int(converged), "d",
                 description="1 when the success fits of every teacher passed their checks (R-hat, ESS, divergences)")
studies.headline("bayes_cells_not_graceful", len(not_graceful), "d",
                 description=f"variants x teachers where bayes misses the graceful rule, of {len(bayes) - len(teachers)}")
lines = []
for t in teachers:
    ref = row(t, "correct cues", "bayes")
    g, s_ = row(t, "correct cues", "bayes-gaze"), row(t, "correct cues", "bayes-speech")
    lines.append(f"{t}: with correct cues (d) minus none {ref.contrast:+.2f} [{ref.hdi_low:+.2f}, {ref.hdi_high:+.2f}] "
                 f"({ref.finding}); gaze alone {g.contrast:+.2f} [{g.hdi_low:+.2f}, {g.hdi_high:+.2f}] ({g.finding}), "
                 f"speech alone {s_.contrast:+.2f} [{s_.hdi_low:+.2f}, {s_.hdi_high:+.2f}] ({s_.finding}); "
                 f"tuned Eq. 3 {row(t, 'correct cues', 'alpha-tuned').contrast:+.2f}.")
    lines.append(f"{t}, (d) under the faults: " + "; ".join(
        f"{v} {row(t, v, 'bayes').contrast:+.2f} [{row(t, v, 'bayes').hdi_low:+.2f}, {row(t, v, 'bayes').hdi_high:+.2f}]"
        f" ({row(t, v, 'bayes').finding})" for v in faults) + ".")
if not converged:
    lines.append("The success model missed its checks (R-hat max "
                 + ", ".join(f"{t} {f['diagnostics']['r_hat_max']:.3f}" for t, f in summary.items())
                 + "), so the rule concludes nothing; the intervals below are read as numbers only.")
lines.append(f"(d)'s HDI lies below none's in {len(below)} of {len(bayes)} (variant, teacher) cells"
             + (f": {', '.join(f'{r.variant} ({r.teacher})' for r in below.itertuples())}" if len(below) else "")
             + f"; it misses the graceful rule in {len(not_graceful)} of {len(bayes) - len(teachers)} perturbed cells; "
             f"the worst is {worst.variant} ({worst.teacher}) at {worst.contrast:+.2f}.")
display(Markdown("\n".join(f"- {ln}" for ln in lines)))

# %%
t0 = teachers[0]
studies.verdict(
    question="Does the working cue model (d) stay at least as good as no cues when the cues are wrong or the "
             "sensors, window or pitch tracker change?",
    # the posterior-value sentence in full is printed above; the verdict keeps its counts (one line, <= 400)
    sentence=(("" if converged else "Not converged (no conclusion by the rule): ")
              + f"over {S} evaluation sessions x {M} situations, (d)'s 94% HDI lies below no cues' in "
              f"{len(below)} of {len(bayes)} variant x teacher cells and misses the graceful rule in "
              f"{len(not_graceful)} perturbed cells; worst {worst.variant} ({worst.teacher}) "
              f"{worst.contrast:+.2f}; with correct cues gaze alone "
              f"{row(t0, 'correct cues', 'bayes-gaze').contrast:+.2f}, speech alone "
              f"{row(t0, 'correct cues', 'bayes-speech').contrast:+.2f} over none ({t0}); bayes vs bayes-point: "
              + ("" if pv_converged else "(not converged) ")
              + f"pays in {len(pays)}, costs in {len(costs)} of {len(pv)} cells."),
    key_figure="robustness",
    key_numbers=["bayes_cells_below_none", "bayes_cells_not_graceful", "naive_bayes_minus_none",
                 "graded_bayes_minus_none"])
