"""Where cues help (study 08): curves of paired experiments, their fit, and the rule that reads them.

A *curve* is a set of :func:`cuebench.sim.loop.experiment.run_experiment` datasets, one per
point (a teacher spread, a cue reliability), run on the same session seeds and with the same
conditions. Within a session every point is tested in the same situations (they come from the
session seed alone), so a curve is one paired design: :func:`fit_curve` fits the hierarchical
success model (:func:`cuebench.models.success_analysis.success.fit_success`) once per curve, with one condition
per (point, method) and the session and situation effects shared by all of them.

The rule (:func:`cue_effect`), fixed before any data: cues *help* at a point when the 94% HDI
of the population success difference ``p(method) - p(none)`` lies above 0, *hurt* when it lies
below 0, and are *unclear* otherwise; a fit that failed R-hat, ESS or divergences gives
*unconverged* and no verdict.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from cuebench.models.common.errors import CuebenchError
from cuebench.models.success_analysis.success import hdi_rule
from cuebench.sim.loop.experiment import novelty

EFFECTS = ("helps", "hurts", "unclear", "unconverged")


_WORDS = {"above": "helps", "below": "hurts", "contains 0": "unclear", "not converged": "unconverged"}


def cue_effect(hdi, converged: bool) -> str:
    """The verdict of one contrast ``method - none`` from its 94% HDI ``(low, high)`` (module docstring)."""
    return _WORDS[hdi_rule(hdi, bool(converged))]


def band(points, effects, which: str = "helps") -> list:
    """The points whose verdict is ``which``, in curve order."""
    points, effects = list(points), list(effects)
    if len(points) != len(effects):
        raise CuebenchError(f"band: {len(points)} points but {len(effects)} verdicts")
    if which not in EFFECTS:
        raise CuebenchError(f"band: which must be one of {EFFECTS}, got {which!r}")
    return [p for p, e in zip(points, effects) if e == which]


def curve_outcomes(runs: dict, methods) -> tuple[np.ndarray, list[str]]:
    """Outcomes (point x method, session, situation) of a curve and their names ``"point|method"``."""
    if len(runs) < 1:
        raise CuebenchError("curve: need at least one run")
    first = next(iter(runs.values()))
    ys, names = [], []
    for point, ds in runs.items():
        if list(ds["session"].values) != list(first["session"].values) or ds.sizes["situation"] != first.sizes["situation"]:
            raise CuebenchError(f"curve: point {point!r} was run on other sessions or situations than the first")
        for m in methods:
            if m not in ds["condition"].values:
                raise CuebenchError(f"curve: point {point!r} has no condition {m!r}")
            ys.append(ds["success"].sel(condition=m).values)
            names.append(f"{point}|{m}")
    return np.stack(ys), names


#: Draws (and tuning steps) of each attempt of a curve's fit, as multiples of ``draws``: a fit that fails
#: its diagnostics is refitted longer with the next seed. Measured on the spread curve of a fresh report
#: (24 conditions x 10 sessions x 3 situations): R-hat 1.0086 with bulk ESS 324 at 1000 draws, R-hat
#: 1.0107 (sigma_session) at 2000, 1.0014 at 4000.
ATTEMPTS = (1, 2, 4)


def fit_curve(runs: dict, methods=("none", "alpha", "bayes"), draws: int = 1000, seed: int = 0) -> dict:
    """One hierarchical fit per curve; rows per (point, method) and per contrast against ``none``.

    A fit that fails its diagnostics is refitted with more draws (:data:`ATTEMPTS`, seeds ``seed``,
    ``seed + 1``, ...); the returned ``diagnostics`` are those of the fit used, with ``attempts``, and
    an unconverged last attempt's contrasts read ``unconverged``.
    """
    from cuebench.models.success_analysis.success import fit_success
    from cuebench.sim.cores import available_cores

    y, names = curve_outcomes(runs, methods)
    others = [m for m in methods if m != "none"]
    pairs = [(f"{p}|{m}", f"{p}|none") for p in runs for m in others]
    for attempt, factor in enumerate(ATTEMPTS, start=1):
        fit = fit_success(y, names, pairs=pairs, draws=factor * draws, tune=factor * draws, seed=seed + attempt - 1,
                          cores=available_cores())
        if fit["diagnostics"]["converged"]:
            break
    fit["diagnostics"] = {**fit["diagnostics"], "attempts": attempt}
    ok = bool(fit["diagnostics"]["converged"])
    rates = pd.DataFrame([{"point": n.split("|")[0], "method": n.split("|")[1], "rate": c["success_rate"],
                           "mean": c["population"]["mean"], "low": c["population"]["hdi94"][0],
                           "high": c["population"]["hdi94"][1]} for n, c in fit["conditions"].items()])
    contrasts = pd.DataFrame([{"point": r["a"].split("|")[0], "method": r["a"].split("|")[1], "mean": r["mean"],
                               "low": r["hdi94"][0], "high": r["hdi94"][1], "p_better": r["p_a_better"],
                               "sign_p": r["exact_p"], "effect": cue_effect(r["hdi94"], ok)}
                              for r in fit["contrasts"]])
    return {"rates": rates, "contrasts": contrasts, "diagnostics": fit["diagnostics"]}


def pooled_novelty(curves: dict, methods) -> pd.DataFrame:
    """One row per episode of every run (``run``, ``session``, ``method``, ``novelty``, ``success``), the
    input of :func:`novelty_table`; ``curves`` maps a curve name to its runs (point label -> experiment)."""
    frames = []
    for curve, runs in curves.items():
        for label, ds in runs.items():
            nov = novelty(ds).values                                       # (session, situation)
            sessions = np.broadcast_to(ds["session"].values[:, None], nov.shape)
            for m in methods:
                frames.append(pd.DataFrame({"run": f"{curve}:{label}", "session": sessions.ravel().astype(int),
                                            "method": m, "novelty": nov.ravel(),
                                            "success": ds["success"].sel(condition=m).values.ravel().astype(int)}))
    if not frames:
        raise CuebenchError("pooled novelty: no runs")
    return pd.concat(frames, ignore_index=True)


def novelty_table(pooled: pd.DataFrame, edges, n_boot: int = 2000, seed: int = 0) -> pd.DataFrame:
    """Success per novelty bin and method, with 94% intervals from a bootstrap over sessions.

    ``pooled`` has one row per episode: ``run``, ``session``, ``method``, ``novelty`` (m), ``success``.
    Sessions (the unit that is independent) are resampled within each run; a bin's rate is
    the mean success of its episodes in the resample.
    """
    need = {"run", "session", "method", "novelty", "success"}
    if not need <= set(pooled.columns):
        raise CuebenchError(f"novelty table: need columns {sorted(need)}, got {sorted(pooled.columns)}")
    edges = np.asarray(edges, float)
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
        raise CuebenchError(f"novelty bins: need increasing edges, got {edges}")
    df = pooled.assign(bin=np.digitize(pooled["novelty"].values, edges[1:-1]))
    units = df[["run", "session"]].drop_duplicates().reset_index(drop=True)
    runs = units.groupby("run").indices
    rng = np.random.default_rng(seed)
    key = pd.MultiIndex.from_frame(df[["run", "session"]])
    unit_of = units.set_index(["run", "session"]).assign(u=np.arange(len(units)))["u"].reindex(key).values
    cells = df.groupby(["method", "bin"]).indices
    boot = {c: [] for c in cells}
    for _ in range(int(n_boot)):
        weight = np.zeros(len(units))
        for idx in runs.values():
            np.add.at(weight, rng.choice(idx, size=idx.size), 1.0)
        w = weight[unit_of]
        for c, rows in cells.items():
            tw = w[rows].sum()
            boot[c].append(np.nan if tw == 0 else float(np.dot(w[rows], df["success"].values[rows]) / tw))
    out = []
    for (m, b), rows in cells.items():
        draws = np.asarray(boot[(m, b)])
        draws = draws[np.isfinite(draws)]
        out.append({"method": m, "bin": f"{1e3 * edges[b]:.0f}-{1e3 * edges[b + 1]:.0f} mm", "low_edge": edges[b],
                    "episodes": rows.size, "rate": float(df["success"].values[rows].mean()),
                    "low": float(np.quantile(draws, 0.03)), "high": float(np.quantile(draws, 0.97))})
    return pd.DataFrame(out).sort_values(["low_edge", "method"]).reset_index(drop=True)


#: Does a third cue add to gaze and speech? Model (d) learning from the N-cue product of each cue set (each set
#: with its own calibration on the same expert sessions), against ``none``, paired within each session.
THIRD_CUE = "pointing"
CUE_SETS = {"bayes": ("gaze", "speech"), f"bayes+{THIRD_CUE}": ("gaze", "speech", THIRD_CUE)}
#: Sessions x situations of the comparison: ``small`` in ``make report``, ``full`` with ``CUEBENCH_FULL=1``.
CUE_SET_SIZES = {"small": {"n_sessions": 10, "n_situations": 3}, "full": {"n_sessions": 10, "n_situations": 10}}


def cue_set_conditions() -> list:
    """``none`` and model (d) with each cue set of :data:`CUE_SETS` (one session's demonstrations for all)."""
    from cuebench.sim.loop.experiment import Condition

    return [Condition("none")] + [Condition(name, "bayes", bayes_model="d", cues=cues) for name, cues in CUE_SETS.items()]


def fit_cue_sets(ds, draws: int = 1000, seed: int = 0) -> dict:
    """The hierarchical success model on a :func:`cue_set_conditions` experiment: rates, the contrasts
    ``bayes+<cue> - bayes`` (does the third cue add?) and each cue set ``- none``, and their verdicts.

    Refitted longer with the next seed while the diagnostics fail (:data:`ATTEMPTS`), as :func:`fit_curve`.
    """
    from cuebench.models.success_analysis.success import fit_success
    from cuebench.sim.cores import available_cores

    names = ["none", *CUE_SETS]
    y = np.stack([ds["success"].sel(condition=n).values for n in names])
    third, pair = names[2], (names[2], names[1])
    pairs = [pair, (names[1], "none"), (third, "none")]
    for attempt, factor in enumerate(ATTEMPTS, start=1):
        fit = fit_success(y, names, pairs=pairs, draws=factor * draws, tune=factor * draws, seed=seed + attempt - 1,
                          cores=available_cores())
        if fit["diagnostics"]["converged"]:
            break
    ok = bool(fit["diagnostics"]["converged"])
    rates = pd.DataFrame([{"condition": n, "cues": ", ".join(CUE_SETS.get(n, ())) or "-", "rate": c["success_rate"],
                           "mean": c["population"]["mean"], "low": c["population"]["hdi94"][0],
                           "high": c["population"]["hdi94"][1]} for n, c in fit["conditions"].items()])
    contrasts = pd.DataFrame([{"contrast": f"{r['a']} - {r['b']}", "mean": r["mean"], "low": r["hdi94"][0],
                               "high": r["hdi94"][1], "p_better": r["p_a_better"], "sign_p": r["exact_p"],
                               "verdict": hdi_rule(r["hdi94"], ok)} for r in fit["contrasts"]])
    return {"rates": rates, "contrasts": contrasts, "diagnostics": {**fit["diagnostics"], "attempts": attempt}}


_ADDS = {"above": "adds to", "below": "takes away from", "contains 0": "neither adds to nor takes away from "
         "(94% HDI contains 0)", "not converged": "has no verdict on (the fit did not converge)"}


def cue_set_sentence(fit: dict, n_sessions: int, n_situations: int) -> str:
    """The computed verdict of :func:`fit_cue_sets` in one sentence."""
    rates = fit["rates"].set_index("condition")
    c = fit["contrasts"].set_index("contrast")
    names = list(CUE_SETS)
    add = c.loc[f"{names[1]} - {names[0]}"]
    word = _ADDS[add["verdict"]]
    fmt = lambda n: f"{rates.loc[n, 'mean']:.2f} [{rates.loc[n, 'low']:.2f}, {rates.loc[n, 'high']:.2f}]"  # noqa: E731
    plural = "s" if n_situations != 1 else ""
    return (f"On {n_sessions} held-out naive sessions x {n_situations} situation{plural}, {THIRD_CUE} {word} gaze and "
            f"speech "
            f"for model (d): population success none {fmt('none')}, gaze+speech {fmt(names[0])}, "
            f"gaze+speech+{THIRD_CUE} {fmt(names[1])}; difference {add['mean']:+.2f} "
            f"[{add['low']:+.2f}, {add['high']:+.2f}] (94% HDI).")


__all__ = ["ATTEMPTS", "CUE_SETS", "CUE_SET_SIZES", "EFFECTS", "THIRD_CUE", "band", "cue_effect", "cue_set_conditions",
           "cue_set_sentence", "curve_outcomes", "fit_cue_sets", "fit_curve", "novelty_table", "pooled_novelty"]
