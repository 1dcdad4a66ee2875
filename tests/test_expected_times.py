"""The report scheduler's expected times: the last run's run.json, else notebooks/expected_times.json, else a default."""
import json

import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.workbench.build_data import BUILDERS
from cuebench.sim.workbench.report import discover, expected_times as et, scheduling
from cuebench.sim.workbench.studies import ROOT


def _run_json(path, studies=(), builds=()):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({
        "meta": {"data_builds": [{"name": n, "status": s, "wall_s": w} for n, s, w in builds]},
        "studies": [{"study": n, "status": s, "wall_s": w} for n, s, w in studies]}))
    return path


def _notebooks(tmp_path, times=None):
    nb = tmp_path / "nb"
    nb.mkdir()
    for name in ("01_a", "02_b", "03_c"):
        (nb / f"{name}.py").write_text("# %%\n# needs: none\nx = 1\n")
    if times is not None:
        (nb / et.FILE_NAME).write_text(json.dumps({"studies": times, "data": {"shape_prior": 70.0}}))
    return nb


def _scheduled_costs(monkeypatch, out, nb):
    """The expected seconds build_report hands the scheduler (the studies "run" without running)."""
    seen = {}

    def fake_run_tasks(selected, out, timeout, say, workers, extra_env, expected_s):
        seen.update(expected_s)
        return [scheduling.StudyResult(study=p.stem, status="ok", wall_s=1.0) for p in selected], []

    monkeypatch.setattr(scheduling, "_run_tasks", fake_run_tasks)
    scheduling.build_report(out, nb, quiet=True)
    return seen


def test_last_run_wins_over_the_committed_file(tmp_path, monkeypatch):
    nb = _notebooks(tmp_path, {"01_a": 5.0, "02_b": 7.0})
    out = tmp_path / "out"
    _run_json(out / "run.json", studies=[("01_a", "ok", 40.0), ("02_b", "failed", 1.0)],
              builds=[("shape_prior", "built", 12.5), ("cue_prior", "failed", 3.0)])
    costs = _scheduled_costs(monkeypatch, out, nb)
    # 01_a and shape_prior from the run; 02_b failed there, so the file's; 03_c is in neither
    assert costs == {"01_a": 40.0, "02_b": 7.0, "shape_prior": 12.5}


@pytest.mark.parametrize("content", [None, "{not json", "[1, 2]", '{"studies": 3}',
                                     '{"studies": [{"study": "01_a", "status": "ok", "wall_s": "long"}]}',
                                     '{"studies": [{"study": "01_a", "status": "ok", "wall_s": -4}]}'])
def test_without_a_usable_run_json_the_committed_file_applies(tmp_path, monkeypatch, content):
    nb = _notebooks(tmp_path, {"01_a": 5.0, "02_b": 7.0})
    out = tmp_path / "out"
    if content is not None:
        out.mkdir()
        (out / "run.json").write_text(content)
    assert _scheduled_costs(monkeypatch, out, nb) == {"01_a": 5.0, "02_b": 7.0, "shape_prior": 70.0}


def test_without_either_the_defaults_apply(tmp_path, monkeypatch):
    nb = _notebooks(tmp_path)
    real_run_tasks = scheduling._run_tasks
    assert _scheduled_costs(monkeypatch, tmp_path / "out", nb) == {}
    captured = {}

    def fake_run_study(path, out, timeout=900, progress=None, extra_env=None, stopped=None):
        captured[path.stem] = True
        return scheduling.StudyResult(study=path.stem, status="ok", wall_s=0.0)

    monkeypatch.setattr(scheduling, "run_study", fake_run_study)
    tasks_seen = []
    real_critical = scheduling._critical_path

    def spy(tasks):
        tasks_seen.extend(tasks)
        return real_critical(tasks)

    monkeypatch.setattr(scheduling, "_critical_path", spy)
    real_run_tasks(discover(nb), tmp_path / "out", 10, lambda m: None, 1, {}, {})
    assert {t.name: t.cost for t in tasks_seen} == {n: et.DEFAULT_STUDY_S for n in ("01_a", "02_b", "03_c")}
    assert set(captured) == {"01_a", "02_b", "03_c"}


def test_a_malformed_committed_file_is_one_clear_error(tmp_path):
    nb = _notebooks(tmp_path)
    (nb / et.FILE_NAME).write_text('{"studies": {"01_a": 5}}')
    with pytest.raises(CuebenchError, match="expected_times.json: not an expected-times file"):
        et.expected_times(nb, tmp_path / "run.json")


def test_write_from_a_run_keeps_what_the_run_did_not_finish(tmp_path):
    nb = _notebooks(tmp_path, {"01_a": 5.0, "02_b": 7.0, "09_gone": 3.0})
    run = _run_json(tmp_path / "out" / "run.json", studies=[("01_a", "ok", 40.04), ("02_b", "failed", 1.0)],
                    builds=[("cue_prior", "built", 91.26)])
    et.write_expected_times(run, nb)
    doc = json.loads((nb / et.FILE_NAME).read_text())
    assert doc["studies"] == {"01_a": 40.0, "02_b": 7.0}          # 09_gone has no notebook any more
    assert doc["data"] == {"shape_prior": 70.0, "cue_prior": 91.3}
    assert et.expected_times(nb, tmp_path / "absent.json") == {"01_a": 40.0, "02_b": 7.0,
                                                               "shape_prior": 70.0, "cue_prior": 91.3}


def test_write_command_refuses_a_run_without_finished_tasks(tmp_path, capsys):
    nb = _notebooks(tmp_path)
    run = _run_json(tmp_path / "run.json", studies=[("01_a", "failed", 2.0)])
    assert et.main(["--run", str(run), "--notebooks", str(nb)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("expected_times: error:") and "no finished study" in err[0]
    assert not (nb / et.FILE_NAME).exists()


def test_the_committed_file_covers_every_study_and_build():
    times = et.committed_times(ROOT / "notebooks")
    assert {p.stem for p in discover(ROOT / "notebooks")} | {b.name for b in BUILDERS} <= set(times)
