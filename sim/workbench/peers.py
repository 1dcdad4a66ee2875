"""Against today's methods (study 10): per-teacher fits, the tables, and the rule that reads them.

The experiment (:mod:`cuebench.sim.loop.peer_experiments`) is one paired run per teacher, so each
teacher gets its own hierarchical success model (:func:`cuebench.models.success_analysis.success.fit_success`) with
one condition per method, the session and situation effects shared by the methods.

The rule, fixed before any data (:func:`contrast_effect`, study 08's
:func:`cuebench.sim.workbench.where_cues.cue_effect`): for a contrast ``a - b`` of population
success, ``a`` *helps* (is better) when the 94% HDI lies above 0, *hurts* (is worse) when it lies
below 0, and is *unclear* otherwise; an unconverged fit gives *unconverged* and no verdict. The
contrasts (:func:`contrast_pairs`): the paper's method with the default cue model (``bayes``)
against every peer and against itself without cues (``none``), and ``tpgmm-bayes`` against
``tpgmm`` (the cue gain on the successor method). ``promp-oracle`` is told which object matters
at which event, so it is an upper bound: it is fitted and shown, never contrasted as a peer.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.workbench.where_cues import ATTEMPTS, cue_effect

#: The paper's method with the default cue model, the method every peer is contrasted against.
PAPER = "bayes"
#: The peers (methods a reviewer names today), in the study's order.
PEERS = ("tpgmm", "tpgmm-bayes", "promp", "promp-via", "dmp")
#: Told which object matters at which event: an upper bound, never a peer.
UPPER_BOUND = "promp-oracle"
#: Every method of the study, in its order.
METHODS = ("none", PAPER, *PEERS, UPPER_BOUND)
#: Longest verdict sentence the report accepts (:func:`cuebench.sim.workbench.studies.verdict`).
SENTENCE_LIMIT = 400


def contrast_pairs(methods=METHODS) -> list[tuple[str, str]]:
    """The contrasts ``(a, b)`` of the study among ``methods`` (module docstring)."""
    methods = list(methods)
    if PAPER not in methods:
        raise CuebenchError(f"peer contrasts: the methods must include {PAPER!r}, got {methods}")
    pairs = [(PAPER, b) for b in ("none", *PEERS) if b in methods]
    if "tpgmm-bayes" in methods and "tpgmm" in methods:
        pairs.append(("tpgmm-bayes", "tpgmm"))
    return pairs


def contrast_effect(hdi, converged: bool) -> str:
    """The verdict (``helps``, ``hurts``, ``unclear``, ``unconverged``) of a contrast from its 94% HDI."""
    return cue_effect(hdi, converged)


def tables(fit: dict, teacher: str) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Rates (one row per method) and contrasts (one row per pair) of one teacher's fit.

    ``fit`` is what :func:`cuebench.models.success_analysis.success.fit_success` returns (``conditions``,
    ``contrasts``, ``diagnostics``); an unconverged fit's contrasts read ``unconverged``.
    """
    for key in ("conditions", "contrasts", "diagnostics"):
        if key not in fit:
            raise CuebenchError(f"peer tables: the fit has no {key!r} (not a fit_success result)")
    ok = bool(fit["diagnostics"]["converged"])
    rates = pd.DataFrame([{"teacher": teacher, "method": m, "rate": c["success_rate"], "mean": c["population"]["mean"],
                           "low": c["population"]["hdi94"][0], "high": c["population"]["hdi94"][1]}
                          for m, c in fit["conditions"].items()])
    contrasts = pd.DataFrame([{"teacher": teacher, "a": r["a"], "b": r["b"], "mean": r["mean"], "low": r["hdi94"][0],
                               "high": r["hdi94"][1], "p_a_better": r["p_a_better"],
                               "effect": contrast_effect(r["hdi94"], ok)} for r in fit["contrasts"]],
                             columns=["teacher", "a", "b", "mean", "low", "high", "p_a_better", "effect"])
    return rates, contrasts


def fit_teacher(ds, teacher: str, methods=METHODS, draws: int = 1000, seed: int = 0) -> dict:
    """One teacher's hierarchical fit (refitted longer while it fails its diagnostics, as study 08's curves).

    ``ds``: one teacher's experiment (condition, session, situation). Returns ``rates``,
    ``contrasts`` (:func:`tables`) and ``diagnostics`` (with ``attempts``).
    """
    from cuebench.models.success_analysis.success import fit_success
    from cuebench.sim.cores import available_cores

    missing = [m for m in methods if m not in ds["condition"].values]
    if missing:
        raise CuebenchError(f"peer fit ({teacher}): the experiment has no condition {', '.join(missing)}")
    y = np.stack([ds["success"].sel(condition=m).values for m in methods])
    for attempt, factor in enumerate(ATTEMPTS, start=1):
        fit = fit_success(y, list(methods), pairs=contrast_pairs(methods), draws=factor * draws, tune=factor * draws,
                          seed=seed + attempt - 1, cores=available_cores())
        if fit["diagnostics"]["converged"]:
            break
    fit["diagnostics"] = {**fit["diagnostics"], "attempts": attempt}
    rates, contrasts = tables(fit, teacher)
    return {"rates": rates, "contrasts": contrasts, "diagnostics": fit["diagnostics"]}


def rate_grid(rates: pd.DataFrame, column: str = "mean") -> pd.DataFrame:
    """Method x teacher table of one column of the rates (methods in :data:`METHODS` order, teachers as given)."""
    need = {"teacher", "method", column}
    if not need <= set(rates.columns):
        raise CuebenchError(f"rate grid: need columns {sorted(need)}, got {sorted(rates.columns)}")
    teachers = list(dict.fromkeys(rates["teacher"]))
    methods = [m for m in METHODS if m in set(rates["method"])] + [m for m in dict.fromkeys(rates["method"])
                                                                   if m not in METHODS]
    return rates.pivot(index="method", columns="teacher", values=column).loc[methods, teachers]


def interval_grid(rates: pd.DataFrame) -> pd.DataFrame:
    """Method x teacher table of ``"mean [low, high]"`` strings (two decimals)."""
    text = rates.assign(text=[f"{m:.2f} [{lo:.2f}, {hi:.2f}]"
                              for m, lo, hi in zip(rates["mean"], rates["low"], rates["high"])])
    return rate_grid(text, "text")


def effect_counts(contrasts: pd.DataFrame) -> pd.DataFrame:
    """Per contrast ``a - b``: in how many teachers it helps, hurts, is unclear or unconverged."""
    need = {"teacher", "a", "b", "effect"}
    if not need <= set(contrasts.columns):
        raise CuebenchError(f"effect counts: need columns {sorted(need)}, got {sorted(contrasts.columns)}")
    unknown = set(contrasts["effect"]) - {"helps", "hurts", "unclear", "unconverged"}
    if unknown:
        raise CuebenchError(f"effect counts: unknown verdicts {sorted(unknown)}")
    pairs = list(dict.fromkeys(zip(contrasts["a"], contrasts["b"])))
    rows = []
    for a, b in pairs:
        e = contrasts[(contrasts["a"] == a) & (contrasts["b"] == b)]["effect"]
        rows.append({"a": a, "b": b, **{k: int((e == k).sum()) for k in ("helps", "hurts", "unclear", "unconverged")},
                     "teachers": int(e.size)})
    return pd.DataFrame(rows)


def verdict_sentence(contrasts: pd.DataFrame, size: str, n_sessions: int, n_situations: int,
                     not_run=()) -> str:
    """The study's verdict: for each peer, in how many teachers the paper's method with cues is better,
    worse or unclear by the HDI rule (and, room permitting, the teachers where it is worse), and whether
    cues help TP-GMM; at the small size, that it is the small size and how wide the intervals are (what
    differences it can resolve)."""
    counts = effect_counts(contrasts).set_index(["a", "b"])
    n = int(contrasts["teacher"].nunique())
    width = float(np.median(contrasts["high"] - contrasts["low"]))
    head = (f"Small size ({n_sessions} sessions x {n_situations} situations per cell; contrast HDIs median width "
            f"{width:.2f}, so only larger gaps resolve). " if size == "small" else
            f"{n_sessions} sessions x {n_situations} situations per cell. ")
    peers = "; ".join(f"{b} {c['helps']}/{c['hurts']}/{c['unclear']}" for (a, b), c in counts.iterrows()
                      if a == PAPER and b in PEERS)
    body = f"Paper (d) vs peer, teachers where better/worse/unclear of {n}: {peers}."
    if ("tpgmm-bayes", "tpgmm") in counts.index:
        c = counts.loc[("tpgmm-bayes", "tpgmm")]
        body += f" Cues on TP-GMM help for {c['helps']}, hurt for {c['hurts']}."
    unconverged = sorted(set(contrasts.loc[contrasts["effect"] == "unconverged", "teacher"]))
    if unconverged:
        body += f" No verdict (unconverged): {', '.join(unconverged)}."
    if not_run:
        body += f" Not run: {', '.join(not_run)}."
    hurts = contrasts[(contrasts["a"] == PAPER) & (contrasts["effect"] == "hurts")]
    worse = [f"{b} ({', '.join(hurts.loc[hurts['b'] == b, 'teacher'])})" for b in dict.fromkeys(hurts["b"])
             if b in PEERS]
    named = f" Worse than {', '.join(worse)}." if worse else ""
    # the teachers where a peer wins are named when the sentence has room for them (the table has them all)
    sentence = head + body + (named if len(head + body + named) <= SENTENCE_LIMIT else "")
    if len(sentence) > SENTENCE_LIMIT:
        raise CuebenchError(f"peer verdict: {len(sentence)} characters, over the report's {SENTENCE_LIMIT}")
    return sentence


__all__ = ["METHODS", "PAPER", "PEERS", "SENTENCE_LIMIT", "UPPER_BOUND", "contrast_effect", "contrast_pairs",
           "effect_counts", "fit_teacher", "interval_grid", "rate_grid", "tables", "verdict_sentence"]
