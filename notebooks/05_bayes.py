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
# # Bayesian cue models against the alpha rule (Eq. 3)
#
# **Question.** In the paper, $\alpha = 0.5$ in Eq. 3 is "selected empirically", and at that value
# the social cues can at most halve a covariance. How strongly do gaze and speech indicate
# constraints, with what uncertainty, and can a model that learns the strength make a naive
# teacher's five demonstrations generalize?
#
# **Data.** The naive teacher's 5 demonstrations of study 04 (seed 0, near-identical situations),
# annotated with gaze (Eq. 1) and speech (Eq. 2) cues; the expert teacher's 5 demonstrations of
# the same seed as held-out demonstrations of the same skill; expert sessions of other seeds
# (101-106) for the calibrations, built once into `data/processed/` by `make data`.
#
# **Models** (`models/bayesian/bayes.py`, `models/bayesian/bayes_niw.py`, `models/bayesian/bayes_shape.py`):
#
# * *no cues* and *alpha 0.5* (Eq. 3), plug-in Gaussians around the GMR mean;
# * *alpha estimated*: Eq. 3 with $\alpha \sim \mathrm{Beta}(2, 2)$, the deviations
#   $x_{djt} - \hat\mu_{jt} \sim \mathcal N(0, (1 - \alpha c_{djt})\hat\Sigma_{jt})$;
# * *(a)*: $\log s_{djt} = a_j + b\,c_{djt} + f_j(t)$ (random-walk smooth term), generic prior
#   $b \sim \mathcal N(0, 1)$; *(a) calibrated*: the prior on $b$ from a hierarchical fit over 3 expert
#   sessions (model (c));
# * *(b) NIW*: Normal-inverse-Wishart priors on the GMM components, shrinking with the cue mass
#   they cover (MAP-EM, no sampler);
# * *(d) shape*: the relation between the joint cue and the *shape* of the GMR envelope
#   ($\log$ sd relative to its median over time), learned across 6 expert sessions as a hierarchical
#   regression; its predictive $b_{new}$ gives the factor $E[e^{2 b_{new} \bar c_{jt}}]$ that
#   replaces Eq. 3's $1 - \alpha \bar c_{jt}$.
# * *(d) renormalised*: (d)'s factor times a common factor per time step (the frames' ratio kept, so
#   the fused reproduction path is (d)'s) that resets each frame's envelope to a calibrated width;
#   its predictive is that Gaussian envelope; *no cues, widened*: the GMR envelope times one constant.
#
# Everything is sampled by NUTS with fixed seeds; every fit reports R-hat (goal $\le 1.01$), bulk ESS
# ($\ge 400$) and divergences (0).

# %%
# needs: speech_detector shape_prior cue_prior experiment_naive  (derived data in data/processed this study reads; the report builds it first)
import time

import arviz as az
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from cuebench.models.bayesian import bayes as B
from cuebench.models.common import compat
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.fusion import alpha_factor
from cuebench.models.bayesian.bayes_compare import (
    MODELS,
    RENORMALISED_COMMON_SCALE,
    best_model,
    calibration_table,
    compare_models,
    comparison_table,
    precision_shares,
    relative_weighting_cost,
    renormalise_scale,
    scale_parts,
    session_arrays,
)
from cuebench.sim.cores import available_cores
from cuebench.sim.loop.bayes_priors import (
    SHAPE_SEEDS,
    calibration_idata_path,
    ensure_calibration,
    ensure_shape_prior,
    envelope_inputs,
)
from cuebench.sim.loop.evaluate import evaluate
from cuebench.sim.loop.reproduce import learn
from cuebench.sim.teacher.sessions import new_situations, session_demos
from cuebench.sim.workbench import plots, skillplots, studies
from IPython.display import display

studies.start("05_bayes")
SEED = studies.seed(0, name="session")
M = 30                   # new situations per success-rate cell
naive = session_demos("naive", 5, SEED, cues=True)
expert = session_demos("expert", 5, SEED, cues=True)
t = naive["time"].values
events = {"grasp": float(naive["grasp_time"].mean()), "release": float(naive["release_time"].mean())}
try:   # model (c), processed/cue_prior.json: refused when its fit did not converge, even after a refit
    cue_prior, cue_prior_refused = ensure_calibration(), ""
except CuebenchError as exc:
    cue_prior, cue_prior_refused = None, str(exc)
shape_prior = ensure_shape_prior()     # model (d), processed/shape_prior.json
print("model (c) calibrated prior on b:", cue_prior.to_dict() if cue_prior else f"REFUSED: {cue_prior_refused}")
studies.headline("model_c_calibration_used", int(cue_prior is not None), fmt="d",
                 description="1 if model (c)'s calibration passed the convergence gate (R-hat <= 1.01, no divergence)")
print("model (d) predictive b_new: mean %.2f, sd %.2f" % (shape_prior.summary["b_new_mean"],
                                                          shape_prior.summary["b_new_sd"]))

# %% [markdown]
# ## Model (a) on the naive session: posterior, diagnostics, predictive checks
# One fit on all five demonstrations with the GMR envelope reproduction uses (the skill model's
# per-frame GMMs, K by BIC). The InferenceData (posterior, prior and posterior predictive,
# log-likelihood by whole demonstration) is saved to NetCDF.

# %%
model = learn(naive, random_state=SEED)
x, mean, cov, cue, _ = envelope_inputs(naive, model)
data = B.prepare(x, mean, cov, cue, t)
fit_a = B.fit_envelope(data, B.MODEL_A, seed=SEED, predictive=200, cores=available_cores())
fit_alpha = B.fit_envelope(data, B.ALPHA_ESTIMATED, seed=SEED, predictive=200, cores=available_cores())
fit_a.save(studies.data_path("processed", "bayes_05_naive_model_a.nc"))
fit_alpha.save(studies.data_path("processed", "bayes_05_naive_alpha.nc"))
diag_rows = []
for name, fit in (("(a) generic", fit_a), ("alpha estimated", fit_alpha)):
    diag_rows.append({"fit": name, **fit.diagnostics(), "seconds": fit.seconds})
shape_idata = az.from_netcdf(calibration_idata_path("d"))
if cue_prior is not None:
    cal_idata = az.from_netcdf(calibration_idata_path("c"))
    diag_rows.append({"fit": "(c) calibration, 3 expert sessions", **B.diagnostics(cal_idata),
                      "seconds": float("nan")})
diag_rows.append({"fit": "(d) shape calibration, 6 expert sessions",
                  **B.diagnostics(shape_idata, var_names=["mu_a", "tau_a", "mu_b", "tau_b", "a_raw", "b_raw", "sigma"]),
                  "seconds": shape_prior.summary.get("seconds", float("nan"))})
diag = pd.DataFrame(diag_rows).set_index("fit")
display(diag.round(3))
studies.headline("posterior_seconds_model_a", fit_a.seconds, fmt=".1f", unit="s",
                 description="NUTS posterior for one session (5 demos x 2 frames x T=200 x 3), incl. any compilation or cache load; goal <= 60 s")
studies.headline("all_fits_converged", int(diag["ok"].all()), fmt="d",
                 description="1 if every fit above has R-hat <= 1.01, bulk ESS >= 400 and no divergence")

# %% [markdown]
# Posterior of the cue coefficient and of $\alpha$: how much the joint cue tightens the naive
# teacher's envelopes *beyond* what the GMR covariance already says.

# %%
def posterior_panel(ax, draws, ref_val):
    """Histogram of the draws with their 94% HDI and a reference value (the same plot on ArviZ 0.x and 1)."""
    lo, hi = compat.hdi(np.ravel(draws), 0.94)
    ax.hist(np.ravel(draws), bins=50, density=True, color="tab:blue", alpha=0.7)
    ax.hlines(0, lo, hi, color="k", lw=5, label=f"94% HDI [{lo:.2f}, {hi:.2f}]")
    ax.axvline(ref_val, color="tab:red", ls="--", label=f"reference {ref_val:g}")
    ax.legend(fontsize=8)


fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
posterior_panel(axes[0], fit_a.draws("b"), 0.0)
axes[0].set_title("(a): cue coefficient b (log sd per unit cue)")
posterior_panel(axes[1], fit_alpha.draws("alpha"), 0.5)
axes[1].set_title(r"alpha estimated ($\alpha$ = 0.5: Eq. 3)")
bd = shape_prior.b_draws
axes[2].hist(bd, bins=50, density=True, color="tab:purple", alpha=0.7, label=r"(d) $b_{new}$")
if cue_prior is not None:
    bc = np.random.default_rng(SEED).normal(cue_prior.b_mu, cue_prior.b_sd, 4000)
    axes[2].hist(bc, bins=50, density=True, color="tab:gray", alpha=0.6, label="(c) calibrated prior on b")
axes[2].axvline(0.5 * np.log(0.5), color="k", ls=":", label=r"Eq. 3 at c = 1: $\frac{1}{2}\log(1-\alpha)$")
axes[2].set_xlabel("b")
axes[2].legend(fontsize=8)
axes[2].set_title("cue effect learned across expert sessions")
plt.tight_layout()
plt.show()
b_a = fit_a.draws("b")
alpha_d = fit_alpha.draws("alpha")
print(f"(a) b = {b_a.mean():.3f} [{np.quantile(b_a, 0.03):.3f}, {np.quantile(b_a, 0.97):.3f}] (94% interval)")
print(f"alpha = {alpha_d.mean():.3f} [{np.quantile(alpha_d, 0.03):.3f}, {np.quantile(alpha_d, 0.97):.3f}]")
studies.headline("model_a_b_mean", float(b_a.mean()), fmt=".3f",
                 description="naive session, model (a): posterior mean of the residual cue coefficient b")
studies.headline("alpha_estimated_mean", float(alpha_d.mean()), fmt=".3f",
                 ci=[float(np.quantile(alpha_d, 0.03)), float(np.quantile(alpha_d, 0.97))],
                 description="naive session: posterior of Eq. 3's alpha (Beta(2,2) prior), 94% interval")
studies.headline("model_d_b_new", shape_prior.summary["b_new_mean"], fmt=".2f",
                 description=f"model (d): predictive cue coefficient for a new session (sd {shape_prior.summary['b_new_sd']:.2f})")

# %% [markdown]
# Prior and posterior predictive checks (model (a)) on the whitened squared residuals $|z|^2$:
# their mean log (overall width) and its correlation with the cue, per object frame. Tail
# probabilities near 0 or 1 flag misfit. The prior predictive 5-95% range of the variance factor
# shows what the priors allow before seeing data.

# %%
pc = B.predictive_checks(fit_a)
checks = pd.DataFrame({"frame": model.objects_, "mean log|z|^2 (obs)": pc["mean_log_q_obs"],
                       "p prior": pc["p_mean_log_q_prior"], "p posterior": pc["p_mean_log_q_posterior"],
                       "cue corr (obs)": pc["cue_corr_obs"], "p corr prior": pc["p_cue_corr_prior"],
                       "p corr posterior": pc["p_cue_corr_posterior"]}).set_index("frame")
display(checks.round(3))
print("prior predictive variance factor, 5-95%:", np.round(pc["prior_scale2_5_95"], 3))

# %% [markdown]
# ## What model (d) learned: envelope shape against the joint cue in expert sessions
# Per expert session, the log envelope sd (relative to its median over time) against Eq. 3's
# joint spotlight, with the session's posterior mean line.

# %%
from cuebench.models.bayesian.bayes_shape import ShapeSession  # noqa: E402

fig, ax = plt.subplots(figsize=(7, 4))
post = shape_idata.posterior
cc = np.linspace(0, 1, 20)
for i, s in enumerate(SHAPE_SEEDS):
    ds_e = session_demos("expert", 6, s, cues=True)
    m_e = learn(ds_e, random_state=s)
    sess = ShapeSession.from_envelope(m_e.local()[1], m_e.joint_cue().T)
    line = ax.scatter(sess.c.ravel(), sess.y.ravel(), s=8, alpha=0.5, label=f"seed {s}")
    a_s, b_s = float(post["a"].isel(session=i).mean()), float(post["b"].isel(session=i).mean())
    ax.plot(cc, a_s + b_s * cc, color=line.get_facecolor()[0], lw=1)
ax.plot(cc, 0.5 * np.log1p(-0.5 * cc), "k:", lw=2, label=r"Eq. 3, $\alpha$ = 0.5")
ax.set_xlabel(r"joint spotlight $\bar p^G \bar p^S$")
ax.set_ylabel("log envelope sd - median")
ax.legend(fontsize=7, ncol=2)
ax.set_title("expert sessions: the cue marks where the envelope is thin")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## The envelopes each model gives the naive session (cf. Fig. 5)

# %%
m0, c0 = model.local()
w = model.joint_cue().T                                              # (frame, time)
scales = {"no cues": np.ones_like(w), "alpha 0.5": alpha_factor(model.joint_cue(), 0.5),   # Eq. 3
          "(a) generic": fit_a.covariance_scale(w), "alpha estimated": fit_alpha.covariance_scale(w),
          "(d) shape": shape_prior.factor(w)}
fig, axes = plt.subplots(1, 2, figsize=(12, 3.8), sharex=True)
for j, obj in enumerate(model.objects_):
    ax = axes[j]
    for name, s2 in scales.items():
        ax.plot(t, 1e3 * skillplots.sd_profile(c0[j] * s2[j][:, None, None]), label=name)
    plots.mark_events(ax, events, label=False)
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("envelope sd (mm)")
    ax.set_title(f"{obj} frame")
axes[0].legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Held-out comparison, scored by whole demonstrations
# Exact leave-one-demonstration-out refits on the naive session (each fold refits the GMMs with K
# by BIC, the GMR envelopes and every model on the other four demonstrations), plus the expert's
# five demonstrations of the same seed scored by models fitted on all naive demonstrations
# (`split = test`). `lpd` is the log predictive density of whole held-out paths in the object
# frames (nats, summed), coverage the fraction of held-out coordinates inside the 1- and 2-sd
# envelopes (nominal 0.683, 0.954), sharpness the mean envelope sd (m). A Bayesian model's lpd is a
# Monte Carlo mean over posterior draws of whole-path densities, which differ by tens of nats between
# draws, so a few draws carry it: `lpd_mcse` is its Monte Carlo standard error (summed over folds in
# quadrature; draws taken as independent, so it is a lower bound) and `pareto_k_max` the worst Pareto
# k of those means (above 0.7 the error estimate itself is not to be trusted). **Rule, fixed before
# the data** (`cuebench.models.bayesian.bayes_compare.best_model`): the top model is named the best only when
# its lpd exceeds the runner-up's by more than 2 Monte Carlo SE of the gap and neither has a Pareto k
# above 0.7, among the models whose fits pass R-hat <= 1.01, bulk ESS >= 400 and no divergence in
# every fold (a fit that fails them is shown, never named); otherwise the comparison names none.

# %%
arr_n, arr_e = session_arrays(naive), session_arrays(expert)
t0 = time.perf_counter()
compared = [m for m in MODELS if cue_prior is not None or m != "(a) calibrated"]
rows = compare_models(arr_n["x"], arr_n["time"], arr_n["cue"], calibrated=cue_prior, models=compared,
                      traces=arr_n["traces"], shape_prior=shape_prior,
                      test=(arr_e["x"], arr_e["cue"]), seed=SEED,
                      # held-out lpd needs fewer draws than the diagnostics above; no predictive groups
                      fit_kwargs={"draws": 500, "tune": 500, "predictive": 0, "cores": available_cores()})
print(f"comparison: {time.perf_counter() - t0:.0f} s")
table = comparison_table(rows)
for split in ("lodo", "test"):
    display(table[table["split"] == split].set_index("model").round(3))
choice = best_model(rows, "lodo")
k_text = "none (plug-in models)" if choice["pareto_k_max"] is None else f"{choice['pareto_k_max']:.2f}"
print(f"not converged in some fold (never named): {', '.join(choice['not_converged']) or 'none'}")
print(f"top of the others: {choice['top']}, {choice['gap']:.1f} nats above {choice['runner_up']}; Monte Carlo SE "
      f"of the gap {choice['gap_mcse']:.1f} nats; worst Pareto k of the two {k_text} -> best: "
      f"{choice['best'] or 'none clear'}")
left_out = f" (not converged: {', '.join(choice['not_converged'])})" if choice["not_converged"] else ""
best = {"model": (choice["best"] or f"none clear (top {choice['top']}, within Monte Carlo error)") + left_out}
studies.headline("lodo_best_model", choice["best"] or "none clear",
                 description="naive session: best held-out (leave-one-demonstration-out) lpd among converged fits, "
                             "named only when it leads by more than 2 Monte Carlo SE and no Pareto k exceeds 0.7")
studies.headline("lodo_top_gap", choice["gap"], fmt=".1f", unit="nats",
                 description=f"naive session, LODO lpd of the top converged model ({choice['top']}) minus the runner-up's "
                             f"({choice['runner_up']})")
studies.headline("lodo_top_gap_mcse", choice["gap_mcse"], fmt=".1f", unit="nats",
                 description="Monte Carlo standard error of that gap (draws taken as independent: a lower bound)")
for r in rows:
    if r["split"] == "lodo":
        studies.headline(f"lodo_lpd_{r['model']}", r["lpd"], fmt=".0f", unit="nats",
                         description=f"naive session, LODO lpd, {r['model']}")

# %% [markdown]
# ## Are the held-out envelopes calibrated? Coverage and PIT
# The same folds, scored by calibration (`cuebench.models.bayesian.calibration`): the fraction of held-out
# coordinates inside each envelope's central 50% and 90% bands per time step and coordinate
# (`coverage_50`, `coverage_90`; band $\mu \pm z\sigma$ with $z = \Phi^{-1}((1+p)/2)$) and of
# held-out points inside its 50% and 90% Mahalanobis ellipsoids in 3-D (`_mahal`; squared radius
# the $\chi^2_3$ quantile), nominal 0.5 and 0.9 for an envelope that is calibrated; and the probability
# integral transform $\Phi((x - \mu)/\sigma)$ of every held-out coordinate under the envelope's
# marginal, uniform if calibrated, U-shaped if the envelope is too narrow (`pit_tails`: its mass in
# the outer two of 10 bins, 0.2 if calibrated; `pit_ks`: its KS distance from the uniform, a summary
# only, since the points of one path are not independent). The envelope scored is the one
# reproduction uses (a Bayesian model's posterior-mean factor). `(d) renormalised` is model (d) with
# its factor renormalised per time step (next sections).

# %%
cal_table = calibration_table(rows)
display(cal_table[cal_table["split"] == "lodo"].set_index("model").drop(columns="split").round(3))
lodo = [r for r in rows if r["split"] == "lodo"]
fig_pit, axes = plt.subplots(2, (len(lodo) + 1) // 2, figsize=(13, 5.2), sharex=True, sharey=True)
for ax, r in zip(axes.ravel(), lodo):
    h = np.asarray(r["pit_hist"])
    ax.bar((np.arange(h.size) + 0.5) / h.size, h * h.size, width=1.0 / h.size, color="tab:blue", alpha=0.7)
    ax.axhline(1.0, color="k", ls=":", lw=1)
    ax.set_title(f"{r['model']}\n90% band covers {r['coverage_90']:.2f}", fontsize=9)
for ax in axes.ravel()[len(lodo):]:
    ax.axis("off")
for ax in axes[-1]:
    ax.set_xlabel("PIT")
for ax in axes[:, 0]:
    ax.set_ylabel("density")
fig_pit.suptitle("naive session, held-out demonstrations (LODO): PIT under each envelope (flat = calibrated)")
plt.tight_layout()
plt.show()
by_model = {r["model"]: r for r in lodo}
for name in ("no cues", "(d) shape", "(d) renormalised"):
    tag = name.replace(" ", "_").replace("(", "").replace(")", "")
    studies.headline(f"lodo_coverage90_{tag}", by_model[name]["coverage_90"], fmt=".3f",
                     description=f"naive session, LODO: fraction of held-out coordinates in {name}'s central 90% band "
                                 "(nominal 0.9)")

# %% [markdown]
# ## In simulation, one session: every model's success in new situations
# **One session (seed 0), labelled as such.** Models (a)-(c) need a NUTS fit per session, so they are
# compared here on the naive teacher's 5 demonstrations of this study only; the reproduction of study 06
# (product of the two frames, geometric IK, PyBullet) with the covariances scaled by each model's
# posterior factor, the same 30 new situations for every row. 95% Wilson intervals cover the test
# situations, not the variation between sessions (the population section below does).

# %%
cells = [("none", None), ("alpha", None), ("bayes", "a"), ("bayes", "b")] + \
    ([("bayes", "c")] if cue_prior is not None else []) + [("bayes", "d")]
succ = []
for priors, which in cells:
    r = evaluate("naive", 5, priors, M, SEED, bayes_model=which, jobs=available_cores())
    label = priors if which is None else f"bayes ({which})"
    succ.append({"priors": label, "success": r["success_rate"], "ci95 low": r["ci95"][0],
                 "ci95 high": r["ci95"][1], "learning incl. priors (s)": r["timings"]["learning_s"]})
    studies.headline(f"one_session_success_{label.replace(' ', '_').replace('(', '').replace(')', '')}",
                     r["success_rate"], fmt=".2f", ci=r["ci95"], scope="one session",
                     description=f"ONE naive session (seed {SEED}), 5 demos, priors={label}: success in {M} new "
                                 "situations (Wilson 95%)")
succ = pd.DataFrame(succ).set_index("priors")
display(succ.round(3))

# %% [markdown]
# ## Over sessions: the default model and its controls
# The report's naive experiment (`cuebench.sim.loop.population_experiments`, 20 evaluation sessions x 20
# new situations, paired; study 06 shows all conditions). `bayes` is the default model
# (`DEFAULT_BAYES_MODEL`, chosen on development sessions); `bayes-point` uses its cue-strength relation at
# the posterior mean without posterior uncertainty (does being Bayesian matter, or only the learned
# strength?); `bayes-placebo` gives it each demonstration's cue traces rolled in time by half the duration
# (same cue statistics, wrong timing: if the gain comes from the cues it should do what `none` does);
# `alpha-tuned` is Eq. 3 at the alpha chosen on development sessions (does (d) learn the cue strength, or
# just shrink harder than alpha 0.5?). Rule (before the data): a contrast is a finding when its 94% HDI
# excludes 0 (`population_view.finding`).

# %%
from cuebench.sim.loop import population_experiments  # noqa: E402
from cuebench.sim.workbench import population_view as pv  # noqa: E402

exp, exp_summary = population_experiments.load("naive")
DEFAULT = exp.attrs["bayes_default"]
shown = ["none", "alpha-tuned", "bayes", "bayes-point", "bayes-placebo"]
display(pv.population_table(exp_summary).loc[shown].round(3))
display(pv.contrast_table(exp_summary).round(3))
fig, ax = plt.subplots(figsize=(8.5, 4.2))
pv.plot_paired_sessions(ax, exp_summary, shown, title=f"naive, 5 demos, bayes = model ({DEFAULT}): "
                        f"{exp.sizes['session']} sessions x {exp.sizes['situation']} situations")
ax.legend(fontsize=8)
plt.tight_layout()
plt.show()
conv = bool(exp_summary["diagnostics"]["converged"])
contrasts = {f"{a}-{b}": pv.finding(pv.contrast(exp_summary, a, b), conv)
             for a, b in (("bayes", "none"), ("bayes", "alpha-tuned"), ("bayes", "bayes-point"),
                          ("bayes", "bayes-placebo"), ("bayes-placebo", "none"))}
for a, b in (("bayes", "none"), ("bayes", "alpha-tuned"), ("bayes", "bayes-point"), ("bayes-placebo", "none")):
    print("-", pv.sentence(exp_summary, a, b))
for cond in shown:
    c = exp_summary["conditions"][cond]
    studies.headline(f"naive5_success_{cond.replace('-', '_')}", c["population"]["mean"], fmt=".2f",
                     ci=c["population"]["hdi94"], scope=f"{exp.sizes['session']} evaluation sessions",
                     description=f"naive, 5 demos, {cond}: population success in a "
                     f"new session ({exp.sizes['session']} evaluation sessions x {exp.sizes['situation']})")
for key in ("bayes-none", "bayes-alpha-tuned"):
    a, b = key.split("-", 1)
    c = pv.contrast(exp_summary, a, b)
    studies.headline(f"contrast_{key.replace('-', '_')}", c["mean"], fmt="+.2f", ci=c["hdi94"],
                     scope=f"{exp.sizes['session']} evaluation sessions",
                     description=f"population success difference {a} - {b} (94% HDI)")

# %% [markdown]
# ## Why (d) predicts worst and reproduces best
# Reproduction fuses the frames by the product of Gaussians, $\hat\Sigma = (\sum_j \Sigma_j^{-1} /
# s_j)^{-1}$, $\hat\mu = \hat\Sigma \sum_j \Sigma_j^{-1} \mu_j / s_j$: a factor $\lambda(t)$
# common to all frames at a time step cancels from $\hat\mu$, and the geometric IK reads $\hat\mu$
# only (`sim/loop/reproduce.py`). So the fused path depends on the frames' *relative* factors
# $s_j / (\prod_k s_k)^{1/J}$, while the held-out lpd scores each frame's envelope by its *absolute*
# width. Per model, at the demonstrations' mean grasp and release times: each frame's factor
# $s_j$, the absolute part $\exp(\overline{\log s})$ (geometric mean over frames), the ratio of the
# frames' factors, and the cube frame's share of the fused precision
# $\mathrm{tr}(\Sigma_j^{-1}/s_j) / \sum_k \mathrm{tr}(\Sigma_k^{-1}/s_k)$ (how hard it pulls the path).

# %%
scales["(d) renormalised"] = RENORMALISED_COMMON_SCALE * renormalise_scale(scales["(d) shape"])
objs = list(model.objects_)
weight_rows = []
for ev, te in events.items():
    i = int(np.argmin(np.abs(t - te)))
    for name, s2 in scales.items():
        parts, share = scale_parts(s2), precision_shares(c0, s2)
        weight_rows.append({"event": ev, "model": name, **{f"s {o}": s2[j, i] for j, o in enumerate(objs)},
                            "absolute (geo. mean)": float(np.exp(parts["log_absolute"][i])),
                            f"s {objs[0]} / s {objs[1]}": s2[0, i] / s2[1, i],
                            f"{objs[1]} precision share": share[1, i]})
weights = pd.DataFrame(weight_rows).set_index(["event", "model"])
display(weights.round(4))
situation = new_situations(1, SEED + 1)[0]
g_d = model.generalize(situation.objects(), priors="scale", cov_scale=scales["(d) shape"])
g_r = model.generalize(situation.objects(), priors="scale", cov_scale=scales["(d) renormalised"])
path_gap = float(np.abs(g_r.mean - g_d.mean).max())
i_grasp = int(np.argmin(np.abs(t - events["grasp"])))
sd_ratio = float(np.sqrt(np.trace(g_r.cov[i_grasp]) / np.trace(g_d.cov[i_grasp])))
print(f"one new situation: largest difference between the fused paths of (d) and (d) renormalised: {path_gap:.1e} m; "
      f"fused sd, renormalised / (d), at the grasp: {sd_ratio:.1f}")
studies.headline("renormalised_path_gap", path_gap, fmt=".1e", unit="m",
                 description="largest difference between the fused reproduction paths of (d) and (d) renormalised "
                             "in a new situation (0 up to rounding: a common factor cancels from the fused mean)")

# %% [markdown]
# **The paradox resolved, and what a model that is both would cost.** (d)'s factor at full cue is
# about $E[e^{2b}]$ with $b$ near -3: the cued frame's envelope is far narrower in variance than the
# GMR's, itself already too narrow for held-out demonstrations of 4 near-copies (the `no cues` row's
# coverage above). That absolute shrinkage is what the lpd punishes; what reproduction uses is the
# ratio between the frames, which makes the cued frame dominate the fused path at the grasp and the
# drop. `(d) renormalised` keeps the ratios (identical fused path, so identical plans and success with
# the geometric IK; `tests/test_calibration.py`) and resets the absolute width per time step to the
# common factor that maximizes the expected log density, times a constant variance factor for the
# held-out spread (`RENORMALISED_COMMON_SCALE`); `no cues, widened` is the plain GMR envelope times its
# own constant (`WIDENED_COMMON_SCALE`), what a calibrated width alone gains. Rule and constants were
# chosen on development sessions (documented in `cuebench.models.bayesian.bayes_compare`;
# `python -m cuebench.sim.loop.lpd_sessions` recomputes them and compares the models on evaluation
# sessions). A path-preserving envelope cannot match a common width if held-out residuals spread like
# the GMR envelope in every frame: it then loses $\frac{D}{2}\sum_j[\log a_j + 1/a_j - 1]$ per time
# step and held-out demonstration, $a_j = \lambda s_j$ (`relative_weighting_cost`), the price of
# (d)'s claim that the cued frame is the tighter one. (d)'s population success is
# `naive5_success_bayes` above, and so is (d) renormalised's.

# %%
top = best_model(rows, "lodo")
d_ren, widened = by_model["(d) renormalised"], by_model["no cues, widened"]
expected_cost = float(relative_weighting_cost(scales["(d) shape"]).sum() * arr_n["x"].shape[0])
print(f"LODO lpd: (d) shape {by_model['(d) shape']['lpd']:.0f} nats, (d) renormalised {d_ren['lpd']:.0f}, "
      f"no cues {by_model['no cues']['lpd']:.0f}, no cues widened {widened['lpd']:.0f}; top converged model "
      f"{top['top']} ({top['gap']:.0f} nats above {top['runner_up']}, Monte Carlo SE {top['gap_mcse']:.1f})")
print(f"no cues widened - (d) renormalised: {widened['lpd'] - d_ren['lpd']:.0f} nats; expected price of keeping "
      f"(d)'s ratios if residuals spread alike in both frames: {expected_cost:.0f} nats")
studies.headline("lodo_lpd_gain_renormalised", d_ren["lpd"] - by_model["(d) shape"]["lpd"], fmt=".0f", unit="nats",
                 description="naive session, LODO lpd of (d) renormalised minus (d)'s (same fused path)")
studies.headline("lodo_lpd_widened_minus_renormalised", widened["lpd"] - d_ren["lpd"], fmt=".0f", unit="nats",
                 description="naive session, LODO lpd of the widened plain GMR envelope minus (d) renormalised's: "
                             "the held-out price of (d)'s frame ratios")

# %% [markdown]
# **Conclusion.** Within the naive session the cues carry almost no information *beyond* the
# statistics: models (a) and *alpha estimated* fit residuals against a GMR covariance that was itself
# fitted to those residuals, so their cue effect is near zero (b and alpha above). What model (a) does
# learn is a recalibration of the envelope (intercept and smooth term), which is why it can win the
# held-out lpd. Its posterior predictive check on the overall width fails: given the scale, time steps
# are treated as independent while residuals are smooth in time (documented in `models/bayesian/bayes.py`). Model
# (d) learns from expert sessions how much thinner the envelope is where the joint cue is on, and
# transfers that with its uncertainty. Whether that helps a new naive session, whether it is more than
# shrinking harder (alpha-tuned) and more than its point estimate, and whether the gain needs the cues'
# timing (placebo), is decided by the rule on the contrasts above; the verdict states it.

# %%
studies.verdict(
    question="Does a model that learns the cue strength across expert sessions make 5 naive demonstrations "
             "generalize, beyond shrinking harder?",
    sentence=(f"Within one naive session the cue adds little (alpha {alpha_d.mean():.2f}, model (a) b "
              f"{b_a.mean():.2f}); model ({DEFAULT}) learned b_new {shape_prior.summary['b_new_mean']:.2f} across "
              f"expert sessions; over {exp.sizes['session']} new naive sessions bayes vs none: {contrasts['bayes-none']}, "
              f"vs alpha-tuned: {contrasts['bayes-alpha-tuned']}, vs its point estimate: {contrasts['bayes-bayes-point']}, "
              f"placebo vs none: {contrasts['bayes-placebo-none']}; best converged held-out lpd: {best['model']}."),
    key_figure=fig,
    key_numbers=["naive5_success_none", "naive5_success_bayes", "contrast_bayes_none", "contrast_bayes_alpha_tuned"])
