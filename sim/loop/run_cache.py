"""Results memoized within one report run, and the GMM fit memo of the teaching loop.

A report runs its studies in several processes; sessions they share (the
same teacher, demonstrations and priors) and the GMM fits behind them are
computed once. ``$CUEBENCH_RUN_CACHE`` names the run's directory
(``python -m cuebench.sim.workbench.report`` makes a fresh one per run, so a
second report recomputes everything); unset, only the in-process memo is
used. Entries are written atomically, so another process never reads a
half-written one.

The GMM memo is exact: EM from k-means with an integer seed is a
deterministic function of the data and the settings
(:meth:`cuebench.models.mixtures.gmm.GMM.settings_key`), so a hit returns the
parameters a fresh fit would (tested).
"""
from __future__ import annotations

import hashlib
import os
import zipfile
from collections import OrderedDict
from pathlib import Path

import numpy as np
from cuebench.models.mixtures.gmm import GMM
from cuebench.models.common.io import write_npz

RUN_CACHE_ENV = "CUEBENCH_RUN_CACHE"

#: In-process memo of GMM fits (a BIC sweep costs seconds; a hit, microseconds).
FIT_MEMO_SIZE = 512
_FITS: OrderedDict = OrderedDict()


def run_cache_dir() -> Path | None:
    """The run cache directory (``$CUEBENCH_RUN_CACHE``), or None when unset."""
    root = os.environ.get(RUN_CACHE_ENV)
    return Path(root) if root else None


def _disk_entry(key) -> Path | None:
    root = run_cache_dir()
    if root is None:
        return None
    return root / f"gmm-{hashlib.sha256(repr(key).encode()).hexdigest()[:32]}.npz"


def _read_entry(path: Path):
    try:
        with np.load(path, allow_pickle=False) as z:
            return (z["weights"], z["means"], z["covariances"],
                    {int(k): float(v) for k, v in zip(z["bic_k"], z["bic_v"])})
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):   # unreadable entry: refit (and rewrite it)
        return None


def memo_fit(gmm: GMM, X) -> GMM:
    """``gmm.fit(X)``, memoized in-process and in the run cache when the fit is repeatable."""
    key = gmm.settings_key(X)
    if key is None:
        return gmm.fit(X)
    n = float(np.shape(X)[0])
    hit = _FITS.get(key)
    disk = _disk_entry(key)
    if hit is None and disk is not None and disk.is_file():
        hit = _read_entry(disk)
        if hit is not None:
            _FITS[key] = hit
    if hit is not None:
        _FITS.move_to_end(key)
        return gmm.set_fitted(*hit[:3], n_samples=n, bic=hit[3])
    gmm.fit(X)
    _FITS[key] = (gmm.weights_.copy(), gmm.means_.copy(), gmm.covariances_.copy(), dict(gmm.bic_))
    if disk is not None:
        ks = np.array(sorted(gmm.bic_), int)
        write_npz(disk, weights=gmm.weights_, means=gmm.means_, covariances=gmm.covariances_,
                  bic_k=ks, bic_v=np.array([gmm.bic_[k] for k in ks], float))
    while len(_FITS) > FIT_MEMO_SIZE:
        _FITS.popitem(last=False)
    return gmm
