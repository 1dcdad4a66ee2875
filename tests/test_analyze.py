"""cuebench analyze on the committed example session: BIC, figures, comparison, one HTML page and a JSON."""
import base64
import json
import re

import numpy as np
import pytest
from cuebench.models.bayesian.bayes_compare import best_model, session_arrays
from cuebench.models.bayesian.bayes_shape import ShapePrior
from cuebench.models.common.data import load_demo_set
from cuebench.models.mixtures.gmm import GMM
from cuebench.sim.paths import raw_dir
from cuebench.sim.workbench.cli import main


@pytest.fixture(scope="module")
def cued(tmp_path_factory):
    d = tmp_path_factory.mktemp("analyze")
    assert main(["import", str(raw_dir("example_session")), "--out", str(d / "set.nc")]) == 0
    assert main(["cues", str(d / "set.nc"), "--out", str(d / "cued.nc")]) == 0
    return d / "cued.nc"


def test_analyze_the_example(cued, tmp_path, capsys):
    shape = tmp_path / "shape.json"
    ShapePrior(np.array([-0.4, -0.2, 0.0, 0.1])).save(shape)
    out = tmp_path / "report"
    assert main(["analyze", str(cued), "--out", str(out), "--no-nuts", "--k-max", "4", "--calibration", str(shape)]) == 0
    err = capsys.readouterr().err
    assert "K by BIC" in err and "held-out comparison" in err and "done" in err
    assert sorted(p.name for p in out.iterdir()) == ["analysis.html", "analysis.json"]
    res = json.loads((out / "analysis.json").read_text())
    ds = load_demo_set(cued)
    assert res["demonstrations"] == 3 and res["speech_source"] == ds.attrs["speech_source"]
    # K by BIC per frame: the reported curve's minimum, and what an independent fit chooses.
    arrays = session_arrays(ds)
    t = arrays["time"]
    for j, obj in enumerate(arrays["objects"]):
        curve = {int(k): v for k, v in res["bic"][obj]["bic"].items()}
        assert sorted(curve) == [1, 2, 3, 4] and res["bic"][obj]["k"] == min(curve, key=curve.get)
        X = np.concatenate([np.broadcast_to(t, (3, t.size))[..., None], arrays["x"][:, j]], -1).reshape(-1, 4)
        assert GMM(range(1, 5)).fit(X).n_components_ == res["bic"][obj]["k"]
    rows = {r["model"]: r for r in res["comparison"]}
    assert set(rows) == {"no cues", "alpha 0.5", "(b) NIW", "(d) shape"}
    for r in rows.values():
        assert len(r["lpd_per_demo"]) == 3 and abs(sum(r["lpd_per_demo"]) - r["lpd"]) < 1e-6 * abs(r["lpd"])
        assert 0 <= r["coverage_1sd"] <= r["coverage_2sd"] <= 1
    assert res["top_model"] == max(rows.values(), key=lambda r: r["lpd"])["model"]
    assert res["best_model"] == best_model(list(rows.values()))["best"]
    assert res["best_model"] in (res["top_model"], None)
    for r in rows.values():   # plug-in models have exact lpds; the Bayesian rows carry their Monte Carlo error
        assert (r["lpd_mcse"] == 0 and r["pareto_k_max"] is None) if r["model"] in ("no cues", "alpha 0.5") \
            else r["lpd_mcse"] >= 0
    page = (out / "analysis.html").read_text()
    pngs = re.findall(r'data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(pngs) == 3 and all(base64.b64decode(p)[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    assert "(d) shape" in page and (res["best_model"] or "none clear") in page


@pytest.mark.parametrize("case", ["two_demos", "bad_calibration"])
def test_analyze_refuses_bad_input(cued, tmp_path, capsys, case):
    path = cued
    args = []
    if case == "two_demos":
        path = tmp_path / "two.nc"
        load_demo_set(cued).isel(demo=[0, 1]).to_netcdf(path, engine="h5netcdf")
    else:
        (tmp_path / "cal.json").write_text('{"kind": "something else"}')
        args = ["--calibration", str(tmp_path / "cal.json")]
    out = tmp_path / "report"
    assert main(["analyze", str(path), "--out", str(out), "--no-nuts", *args]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("cuebench: error:")
    assert not out.exists()


def test_help_names_the_fast_defaults():
    from cuebench.sim.workbench.analyze import FAST
    from cuebench.sim.workbench.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command").choices["analyze"]
    helps = {a.dest: a.help for a in sub._actions}
    for name, value in FAST.items():
        assert f"(default {value})" in helps[name], name
