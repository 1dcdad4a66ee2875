"""PyMC's own NUTS on study 05's envelope model, without and with a BLAS for PyTensor (issue 16).

The model and data of study 05: model (a) (``cuebench.models.bayesian.bayes.MODEL_A``) on
the naive teacher's 5 demonstrations of seed 0 (GMR envelope of the skill
model, gaze x speech cue), ``fit_envelope(..., sampler="pymc")`` with its
defaults (2 chains x 1000 draws + 1000 tuning, 2 cores), end to end with
PyTensor's C compilation in a fresh compile directory. Each configuration runs
in its own process, since PyTensor reads ``blas__ldflags`` once:

- *no BLAS*: ``blas__ldflags=""``, what a pip install on plain Debian gets
  (PyTensor warns "could not link to a BLAS installation" and its C ops fall
  back to loops through NumPy's C API);
- *scipy's OpenBLAS*: :func:`cuebench.sim.workbench.pytensor_blas.configure`.

The peer column is nutpie (the sampler the studies use) on the same data in the
configured process. Sampling rows run once each (minutes on the shared 2-core
machine); the note gives R-hat, bulk ESS, divergences and b, so a faster run
that samples worse shows. Setting ``blas__ldflags`` empty reproduces what
PyTensor's own search finds on this machine but skips the search, so that
row's process does not print the warning; the warning itself is checked in
``tests/test_report.py::test_pytensor_links_scipys_openblas``.

Both PyMC configurations draw the same samples (same seed): the BLAS changes the
speed, not the numbers. The times, ratios and sampling diagnostics of the last
``make bench`` are in ``reports/benchmarks.md``.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

CHILD = r'''
import json, sys, time, warnings
t0 = time.perf_counter()
from cuebench.models.bayesian import bayes as B
from cuebench.sim.loop.bayes_priors import envelope_inputs
from cuebench.sim.loop.reproduce import learn
from cuebench.sim.teacher.sessions import session_demos
naive = session_demos("naive", 5, 0, cues=True)
x, mean, cov, cue, t = envelope_inputs(naive, learn(naive, random_state=0))
data = B.prepare(x, mean, cov, cue, t)
prep = time.perf_counter() - t0
out = {"prep_s": prep}
import pytensor
out["ldflags"] = pytensor.config.blas__ldflags
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    for sampler in sys.argv[1].split(","):
        fit = B.fit_envelope(data, B.MODEL_A, seed=0, predictive=0, sampler=sampler)
        d = fit.diagnostics()
        b = fit.draws("b")
        out[sampler] = {"s": fit.seconds, "rhat": d["rhat_max"], "ess": d["ess_bulk_min"],
                        "div": d["divergences"], "b": float(b.mean()), "b_sd": float(b.std())}
out["blas_warning"] = any("could not link to a BLAS" in str(w.message) for w in caught)
print("RESULT " + json.dumps(out))
'''


def _child(samplers: str, configure: bool) -> dict:
    from cuebench.sim.workbench import pytensor_blas

    env = {k: v for k, v in os.environ.items() if k != "PYTENSOR_FLAGS"}
    with tempfile.TemporaryDirectory(prefix="cuebench-pt-") as compiledir:
        env["PYTENSOR_FLAGS"] = f"base_compiledir={compiledir}"
        if configure:
            pytensor_blas.configure(env)
        else:
            env["PYTENSOR_FLAGS"] += ',blas__ldflags=""'
        proc = subprocess.run([sys.executable, "-c", CHILD, samplers], env=env, capture_output=True,
                              text=True, timeout=3600)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"fit failed ({proc.returncode}): {proc.stderr.strip()[-600:]}")
    out = json.loads(lines[-1][7:])
    out["stderr_blas_warning"] = "could not link to a BLAS" in proc.stderr
    return out


def _note(r: dict) -> str:
    return (f"R-hat {r['rhat']:.3f}, bulk ESS {r['ess']:.0f}, {r['div']} divergences, "
            f"b = {r['b']:.3f} +- {r['b_sd']:.3f}")


def run():
    before = _child("pymc", configure=False)
    after = _child("pymc,nutpie", configure=True)
    warn_b = before["blas_warning"] or before["stderr_blas_warning"]
    warn_a = after["blas_warning"] or after["stderr_blas_warning"]
    nut = after["nutpie"]
    return [
        dict(name="study 05 model (a), PyMC NUTS, no BLAS (blas__ldflags empty)", ours_s=before["pymc"]["s"],
             peer="nutpie", peer_s=nut["s"], ratio=nut["s"] / before["pymc"]["s"], goal="(before the fix)",
             note=f"{_note(before['pymc'])}; flags set empty, so no search and "
                  f"{'yet a' if warn_b else 'no'} BLAS warning"),
        dict(name="study 05 model (a), PyMC NUTS, scipy's OpenBLAS", ours_s=after["pymc"]["s"],
             peer="nutpie", peer_s=nut["s"], ratio=nut["s"] / after["pymc"]["s"],
             goal="no BLAS warning; PyMC ~ nutpie to drop nutpie",
             note=f"{_note(after['pymc'])}; BLAS warning {'shown' if warn_a else 'not shown'}; "
                  f"nutpie: {_note(nut)}"),
        dict(name="study 05 model (a), PyMC NUTS speed-up from BLAS", ours_s=after["pymc"]["s"],
             peer="PyMC without BLAS", peer_s=before["pymc"]["s"], ratio=before["pymc"]["s"] / after["pymc"]["s"],
             goal="> 1x", note=f"data prepared in {after['prep_s']:.1f} s (not in the times)"),
    ]


if __name__ == "__main__":
    for row in run():
        print(row)
