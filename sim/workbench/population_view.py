"""Tables, figures and computed conclusions of a population experiment's summary.

A summary is what :func:`cuebench.sim.loop.experiment.summarize` returns (the
``SUMMARY.json`` of ``cuebench experiment``): per condition the pooled and per-session
success and the population success in a new session with its 94% HDI; per contrast
``a - b`` its posterior mean, HDI, ``P(a > b)`` and the exact sign test over sessions.

The conclusion rule, fixed before any data (:func:`finding`):

- the success model did not converge -> ``"no conclusion"`` (its intervals are not used);
- the 94% HDI of ``p_a - p_b`` lies above 0 -> ``"better"``; below 0 -> ``"worse"``;
- otherwise -> ``"not distinguished"``.

The sign test is shown beside it; when it is significant (p < 0.05) and points the
other way from the posterior mean, :func:`finding` says ``"disagree"`` instead, so a
study shows both rather than one.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from cuebench.models.common.errors import CuebenchError
from cuebench.models.success_analysis.success import hdi_rule

FINDINGS = ("better", "worse", "not distinguished", "no conclusion", "disagree")
_PHRASE = {"better": "succeeds more often than", "worse": "succeeds less often than",
           "not distinguished": "is not told apart from", "no conclusion": "cannot be compared (fit not converged) with",
           "disagree": "is not settled (posterior and sign test disagree) against"}


def _check_summary(summary) -> dict:
    if not isinstance(summary, dict) or not {"conditions", "contrasts", "diagnostics"} <= set(summary):
        raise CuebenchError("summary: expected the experiment summary (conditions, contrasts, diagnostics)")
    return summary


def contrast(summary: dict, a: str, b: str) -> dict:
    """The entry ``a - b`` of the summary's contrasts."""
    for c in _check_summary(summary)["contrasts"]:
        if c["a"] == a and c["b"] == b:
            return c
    known = [f"{c['a']}-{c['b']}" for c in summary["contrasts"]]
    raise CuebenchError(f"contrast {a}-{b} is not in the summary (has {', '.join(known)})")


def finding(c: dict, converged: bool) -> str:
    """The rule of the module docstring applied to one contrast."""
    where = hdi_rule(c["hdi94"], bool(converged))
    if where == "not converged":
        return "no conclusion"
    sign_says = np.sign(c["sessions_a_better"] - c["sessions_b_better"])
    if c["exact_p"] < 0.05 and sign_says != np.sign(c["mean"]):
        return "disagree"
    return {"above": "better", "below": "worse", "contains 0": "not distinguished"}[where]


def sentence(summary: dict, a: str, b: str, label_a: str | None = None, label_b: str | None = None) -> str:
    """One sentence on ``a`` against ``b``, built from the numbers by :func:`finding`."""
    c = contrast(summary, a, b)
    f = finding(c, bool(summary["diagnostics"]["converged"]))
    lo, hi = c["hdi94"]
    return (f"{label_a or a} {_PHRASE[f]} {label_b or b} (difference {c['mean']:+.2f} [{lo:+.2f}, {hi:+.2f}], "
            f"better in {c['sessions_a_better']} vs {c['sessions_b_better']} sessions, sign test "
            f"p = {c['exact_p']:.2g})")


def population_table(summary: dict) -> pd.DataFrame:
    """One row per condition: pooled success, session range, population success in a new session."""
    rows = []
    for name, c in _check_summary(summary)["conditions"].items():
        s = np.asarray(c["session_rates"], float)
        pop = c["population"]
        rows.append({"condition": name, "pooled success": c["success_rate"], "sessions": s.size,
                     "session min": s.min(), "session median": float(np.median(s)), "session max": s.max(),
                     "new session: mean": pop["mean"], "94% HDI low": pop["hdi94"][0],
                     "94% HDI high": pop["hdi94"][1]})
    return pd.DataFrame(rows).set_index("condition")


def contrast_table(summary: dict) -> pd.DataFrame:
    """One row per contrast with the rule's finding."""
    conv = bool(_check_summary(summary)["diagnostics"]["converged"])
    rows = [{"contrast": f"{c['a']} - {c['b']}", "mean": c["mean"], "94% HDI low": c["hdi94"][0],
             "94% HDI high": c["hdi94"][1], "P(a better)": c["p_a_better"],
             "sessions a/b better": f"{c['sessions_a_better']}/{c['sessions_b_better']}",
             "sign test p": c["exact_p"], "finding": finding(c, conv)} for c in summary["contrasts"]]
    return pd.DataFrame(rows).set_index("contrast")


def plot_paired_sessions(ax, summary: dict, names=None, title: str = ""):
    """Each session's success per condition as a line across conditions, population posteriors beside.

    Thin grey lines join one session's rates (the pairing); black diamonds with bars, offset to the
    right of each condition, are the population success in a new session with its 94% HDI.
    """
    conds = _check_summary(summary)["conditions"]
    names = list(conds) if names is None else list(names)
    missing = [n for n in names if n not in conds]
    if missing:
        raise CuebenchError(f"conditions {missing} are not in the summary")
    x = np.arange(len(names))
    rates = np.array([conds[n]["session_rates"] for n in names], float)   # (condition, session)
    jitter = np.linspace(-0.08, 0.08, rates.shape[1])
    for s in range(rates.shape[1]):
        ax.plot(x + jitter[s], rates[:, s], "-", color="0.55", lw=0.7, alpha=0.6, marker=".", ms=3)
    mean = np.array([conds[n]["population"]["mean"] for n in names])
    hdi = np.array([conds[n]["population"]["hdi94"] for n in names])
    ax.errorbar(x + 0.25, mean, yerr=np.abs(hdi.T - mean), fmt="D", color="k", capsize=3,
                label="population, new session (94% HDI)")
    ax.plot([], [], "-", color="0.55", lw=0.7, label=f"one session ({rates.shape[1]})")
    ax.set_xticks(x + 0.1, names, rotation=20)
    ax.set_ylim(-0.03, 1.03)
    ax.set_ylabel("success in new situations")
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title)
    return ax
