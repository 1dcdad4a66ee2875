"""The statistical study of one user's session, without physics (``cuebench analyze``).

From a demonstration set (e.g. imported from a session folder): K by BIC per
object frame and the GMR encoding with its envelopes (Fig. 2 style), the cue
traces over time (Fig. 7 style), and the held-out comparison by whole
demonstrations (:func:`cuebench.models.bayesian.bayes_compare.compare_models`) of no
cues, Eq. 3 and the Bayesian cue models that need no other sessions, plus the
calibrated ones when their calibration file is given. The result is one
self-contained HTML page (figures embedded as PNG) and a JSON of the numbers.

A Bayesian row whose fit fails the convergence checks (R-hat above
:data:`cuebench.models.bayesian.bayes.RHAT_MAX`, bulk ESS below
:data:`cuebench.models.bayesian.bayes.ESS_MIN`, or any divergence) is shown and marked
"not converged", and is never named the best model. Nor is a model whose lead in lpd
lies within the lpd's Monte Carlo error (:func:`cuebench.models.bayesian.bayes_compare.best_model`).
"""
from __future__ import annotations

import base64
import html
import io
import json
import time

import numpy as np
import xarray as xr
from cuebench.models.bayesian.bayes import ESS_MIN, RHAT_MAX, CuePrior
from cuebench.models.bayesian.bayes_compare import best_model, compare_models, fits_converged, session_arrays
from cuebench.models.bayesian.bayes_shape import ShapePrior
from cuebench.models.common.data import cue_names, cue_variable, validate_demo_set
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.fusion import joint_cue
from cuebench.models.mixtures.gmm import GMM
from cuebench.models.common.io import atomic_path, write_json
from cuebench.sim.cores import available_cores

#: Models needing no other sessions; the NUTS ones are skipped with ``nuts=False``.
PLAIN_MODELS = ("no cues", "alpha 0.5", "(b) NIW")
NUTS_MODELS = ("alpha estimated", "(a) generic")
#: Fast defaults, so that a folder of 6 demonstrations is analysed in minutes on 2 cores (docs/command-line.md,
#: ``cuebench analyze``).
#: The comparison runs on every ``stride``-th time step (its NUTS cost scales with the data; BIC and figures
#: use every step).
FAST = dict(k_max=6, draws=1200, tune=600, chains=2, stride=2)


def load_calibrations(paths) -> dict:
    """Calibration files by kind: a CuePrior JSON enables "(a) calibrated", a ShapePrior JSON "(d) shape"."""
    out = {}
    for p in paths or ():
        try:
            with open(p, encoding="utf-8") as fh:
                kind = json.load(fh).get("kind")
        except (OSError, ValueError, AttributeError) as exc:
            raise CuebenchError(f"{p}: unreadable calibration file ({exc})") from None
        if kind == "cuebench.CuePrior":
            out["calibrated"] = CuePrior.load(p)
        elif kind == "cuebench.ShapePrior":
            out["shape_prior"] = ShapePrior.load(p)
        else:
            raise CuebenchError(f"{p}: not a calibration file (kind {kind!r}; expected cuebench.CuePrior or "
                                "cuebench.ShapePrior)")
    return out


def bic_per_frame(ds: xr.Dataset, k_range, seed: int = 0) -> dict:
    """K by BIC for each object frame on all demonstrations' (t, x^(n)): ``{obj: GMM}``."""
    arrays = session_arrays(ds)
    x, t = arrays["x"], arrays["time"]
    n, _, T, D = x.shape
    out = {}
    for j, obj in enumerate(arrays["objects"]):
        X = np.concatenate([np.broadcast_to(t, (n, T))[..., None], x[:, j]], -1).reshape(-1, D + 1)
        out[obj] = GMM(k_range, random_state=seed).fit(X)
    return out


def analyze(ds: xr.Dataset, k_max: int = FAST["k_max"], draws: int = FAST["draws"], tune: int = FAST["tune"],
            chains: int = FAST["chains"], nuts: bool = True, calibrations: dict | None = None, seed: int = 0,
            progress=None, stride: int = FAST["stride"]) -> dict:
    """Run the study; a dict of numbers and figures (PNG bytes under ``"figures"``).

    Parameters
    ----------
    ds : annotated demonstration set (cue traces ``p_<cue>``: ``p_gaze``, ``p_speech``), at least 3 demonstrations.
    k_max : largest K tried by BIC (K = 1..k_max per frame; the comparison's folds use 2..k_max).
    draws, tune, chains : NUTS settings of the Bayesian rows.
    nuts : False skips the NUTS-fitted rows (alpha estimated, (a) generic, (a) calibrated).
    calibrations : from :func:`load_calibrations`.
    stride : the held-out comparison uses every ``stride``-th time step.
    progress : callable(str), optional; told each stage.
    """
    say = progress or (lambda msg: None)
    ds = validate_demo_set(ds, min_demos=3)
    if not cue_names(ds):
        raise CuebenchError("demonstration set: no cue traces (p_gaze, p_speech, ...); run 'cuebench cues' first")
    if int(k_max) < 2:
        raise CuebenchError(f"k_max: need at least 2, got {k_max}")
    if not 1 <= int(stride) <= ds.sizes["time"] // 10:
        raise CuebenchError(f"stride: need 1..{ds.sizes['time'] // 10} (at least 10 time steps kept), got {stride}")
    calibrations = dict(calibrations or {})
    arrays = session_arrays(ds)
    objects, t = arrays["objects"], arrays["time"]
    say(f"K by BIC per frame ({len(objects)} frames, K = 1..{k_max})")
    gmms = bic_per_frame(ds, range(1, int(k_max) + 1), seed)
    models = list(PLAIN_MODELS) + (list(NUTS_MODELS) if nuts else [])
    if "calibrated" in calibrations and nuts:
        models.append("(a) calibrated")
    if "shape_prior" in calibrations:
        models.append("(d) shape")
    say(f"held-out comparison by whole demonstrations ({ds.sizes['demo']} folds, one time step in {stride}: "
        f"{', '.join(models)})")
    t0 = time.perf_counter()
    s = slice(None, None, int(stride))
    rows = compare_models(arrays["x"][:, :, s], t[s], arrays["cue"][:, :, s], models=models,
                          traces={k: v[:, s] for k, v in arrays["traces"].items()},
                          k_range=range(2, int(k_max) + 1), seed=seed,
                          calibrated=calibrations.get("calibrated"), shape_prior=calibrations.get("shape_prior"),
                          fit_kwargs=dict(draws=int(draws), tune=int(tune), chains=int(chains),
                                          cores=available_cores()))
    for r in rows:
        r["converged"] = None if r["rhat_max"] is None else fits_converged(r)   # None: a plug-in, no fit
    # the top converged model, named the best only by more than its lpd's Monte Carlo error; the
    # plug-in models (no cues, alpha 0.5) always take part, so there are always two to compare
    rule = best_model(rows)
    top, best = rule["top"], rule["best"]
    say(f"comparison done in {time.perf_counter() - t0:.0f} s; figures")
    result = {
        "demonstrations": int(ds.sizes["demo"]), "time_steps": int(ds.sizes["time"]), "objects": objects,
        "speech_source": str(ds.attrs.get("speech_source", "unknown")),
        "bic": {o: {"k": int(g.n_components_), "bic": {str(k): v for k, v in g.bic_.items()}} for o, g in gmms.items()},
        "comparison": rows, "best_model": best, "top_model": top,
        "best_rule": {k: rule[k] for k in ("runner_up", "gap", "gap_mcse", "pareto_k_max")},
        "settings": {"k_max": int(k_max), "draws": int(draws), "tune": int(tune), "chains": int(chains),
                     "nuts": bool(nuts), "seed": int(seed), "stride": int(stride), "rhat_max": RHAT_MAX, "ess_min": ESS_MIN,
                     "calibrations": sorted(calibrations)},
        "cue_means": {cue_variable(k): ({o: float(v[..., j].mean()) for j, o in enumerate(objects)} if v.ndim == 3
                                        else float(v.mean())) for k, v in arrays["traces"].items()},
    }
    result["figures"] = figures(ds, arrays, gmms)
    return result


# --------------------------------------------------------------------------- figures

def _png(fig) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def _plot_cues(ax, t, traces, k, objects):
    """Demonstration ``k``'s cue traces: the first per-object cue as Fig. 7's saliency lines, further
    per-object cues dashed, cues common to all objects in black (labelled ``p^<initial>``, as the paper's
    ``p^G`` and ``p^S``)."""
    from cuebench.sim.workbench.plots import plot_saliency

    per_object = [n for n, v in traces.items() if v.ndim == 3]
    for n in per_object[:1]:
        plot_saliency(ax, t, traces[n][k], objects, ylabel=f"demo {k}")
    for n in per_object[1:]:
        for j, o in enumerate(objects):
            ax.plot(t, traces[n][k][:, j], lw=1.0, ls="--", label=f"{o} $p^{n[0].upper()}$")
    for n, v in traces.items():
        if v.ndim == 2:
            ax.plot(t, v[k], color="k", lw=1.0, label=f"$p^{n[0].upper()}$")


def figures(ds, arrays, gmms) -> dict:
    """PNG bytes: ``bic``, ``encoding`` (Fig. 2 style, one row per object frame) and ``cues`` (Fig. 7 style)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from cuebench.sim.workbench.plots import mark_events, object_style, plot_saliency
    from cuebench.sim.workbench.skillplots import demo_lines, envelope, gmm_ellipses

    objects, t, x = arrays["objects"], arrays["time"], arrays["x"]
    out = {}
    fig, ax = plt.subplots(figsize=(5, 3.2))
    for o, g in gmms.items():
        ks = sorted(g.bic_)
        ax.plot(ks, [g.bic_[k] for k in ks], marker="o", label=f"{o} (K = {g.n_components_})", **object_style(o))
    ax.set_xlabel("K")
    ax.set_ylabel("BIC")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out["bic"] = _png(fig)

    fig, axes = plt.subplots(len(objects), 3, figsize=(11, 2.6 * len(objects)), squeeze=False)
    for j, o in enumerate(objects):
        g = gmms[o]
        mean, cov = g.regress(t[:, None], [0], [1, 2, 3])
        for i, dim in enumerate("xyz"):
            a = axes[j, i]
            demo_lines(a, t, x[:, j], dim)
            gmm_ellipses(a, g, dim)
            envelope(a, t, mean, cov, dim, color=object_style(o)["color"], label="GMR $\\pm$ 1 sd")
            a.set_ylabel(f"${dim}^{{({o})}}$ (m)")
            if j == len(objects) - 1:
                a.set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    out["encoding"] = _png(fig)

    n_show = min(ds.sizes["demo"], 6)
    fig, axes = plt.subplots(n_show + 1, 1, figsize=(8, 1.7 * (n_show + 1)), sharex=True, squeeze=False)
    for k in range(n_show):
        a = axes[k, 0]
        _plot_cues(a, t, arrays["traces"], k, objects)
        events = {e: float(ds[f"{e}_time"].values[k]) for e in ("grasp", "release", "this", "there") if f"{e}_time" in ds}
        mark_events(a, events, names=tuple(events), label=k == 0)
    axes[0, 0].legend(fontsize=7, ncol=4, loc="upper right")
    a = axes[n_show, 0]
    plot_saliency(a, t, joint_cue(arrays["traces"]), objects, ylabel="Eq. 3 cue")
    a.set_xlabel("t (s)")
    fig.tight_layout()
    out["cues"] = _png(fig)
    return out


# --------------------------------------------------------------------------- page

def _num(v, fmt="{:.3f}"):
    return "" if v is None else fmt.format(v)


def _best_text(result: dict) -> str:
    """The page's sentence on the best model: its name, or why none is named."""
    rule = result.get("best_rule")
    if result["best_model"] is not None or rule is None:
        return str(result["best_model"])
    return (f"none clear ({result['top_model']} leads {rule['runner_up']} by {rule['gap']:.1f} nats, "
            f"Monte Carlo SE {rule['gap_mcse']:.1f})")


def html_page(result: dict, title: str) -> str:
    img = {k: base64.b64encode(v).decode("ascii") for k, v in result["figures"].items()}
    rows = []
    for r in sorted(result["comparison"], key=lambda r: -r["lpd"]):
        flag = {None: "", True: "yes", False: "<b>no: not used</b>"}[r["converged"]]
        rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in (
            html.escape(r["model"]), _num(r["lpd"], "{:.1f}"), _num(r["coverage_1sd"]), _num(r["coverage_2sd"]),
            _num(r["sharpness"], "{:.4f}"), _num(r["rhat_max"]), _num(r["ess_bulk_min"], "{:.0f}"),
            "" if r["divergences"] is None else r["divergences"], flag)) + "</tr>")
    bic = "".join(f"<li>{html.escape(o)}: K = {b['k']}</li>" for o, b in result["bic"].items())
    s = result["settings"]
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}} table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}} td:first-child{{text-align:left}}</style></head>
<body><h1>{html.escape(title)}</h1>
<p>{result['demonstrations']} demonstrations, {result['time_steps']} time steps, objects
{html.escape(', '.join(result['objects']))}; p<sup>S</sup> from the {html.escape(result['speech_source'])}.</p>
<h2>K by BIC per object frame</h2><ul>{bic}</ul><img src="data:image/png;base64,{img['bic']}">
<h2>Encoding and envelopes per object frame (Fig. 2 style)</h2>
<p>Demonstrations (grey), GMM components (ellipses), GMR mean and 1-sd envelope.</p>
<img src="data:image/png;base64,{img['encoding']}" style="max-width:100%">
<h2>Cue traces (Fig. 7 style)</h2>
<p>Gaze saliency p<sup>G</sup> per object and speech attention p<sup>S</sup> (black) per demonstration;
last row: Eq. 3's joint cue (product of the demonstrations' means).</p>
<img src="data:image/png;base64,{img['cues']}" style="max-width:100%">
<h2>Held-out comparison by whole demonstrations</h2>
<p>Leave one demonstration out, refit everything on the others, score the held-out path in the object frames
(one time step in {s['stride']}).
lpd: log predictive density (nats, sum over folds; higher is better); coverage at 1 and 2 sd (nominal 0.683, 0.954);
sharpness: mean envelope sd (m). Bayesian fits: NUTS {s['draws']} draws after {s['tune']} tuning, {s['chains']} chains;
converged = R-hat &le; {s['rhat_max']}, bulk ESS &ge; {s['ess_min']}, no divergence, else not used.
Best usable model: <b>{html.escape(_best_text(result))}</b>.</p>
<table><tr><th>model</th><th>lpd</th><th>cov. 1 sd</th><th>cov. 2 sd</th><th>sharpness</th><th>R-hat max</th>
<th>ESS min</th><th>divergences</th><th>converged</th></tr>{''.join(rows)}</table>
<p>Numbers: analysis.json beside this page.</p></body></html>
"""


def write_analysis(result: dict, out_dir, title: str = "cuebench analysis") -> tuple:
    """``analysis.html`` (figures embedded) and ``analysis.json`` (the numbers) in ``out_dir``, each atomically."""
    from pathlib import Path

    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise CuebenchError(f"--out: {out_dir} is not a folder")
    numbers = {k: v for k, v in result.items() if k != "figures"}
    page = html_page(result, title)
    json_path = write_json(numbers, out_dir / "analysis.json")
    with atomic_path(out_dir / "analysis.html", suffix=".html") as tmp:
        tmp.write_text(page, encoding="utf-8")
    return out_dir / "analysis.html", json_path
