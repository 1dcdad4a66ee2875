"""The package as users install it: cuebench.models / cuebench.sim only, raw corpus shipped, imports one way."""
from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ["workbench", "loop", "teacher", "world", "robot"]


MODELS_INIT = ROOT / "models" / "__init__.py"


def _code_packages_on_disk():
    """Every folder of models/ and sim/ with an __init__.py, as its installed dotted name."""
    out = set()
    for init in [*(ROOT / "models").rglob("__init__.py"), *(ROOT / "sim").rglob("__init__.py")]:
        out.add("cuebench." + ".".join(init.parent.relative_to(ROOT).parts))
    return out


def _setuptools():
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def _folder(package: str, package_dir: dict) -> Path:
    """Where setuptools takes ``package`` from: its longest ``package-dir`` prefix, then one folder per part."""
    base = max((p for p in package_dir if package == p or package.startswith(p + ".")), key=len)
    return ROOT / package_dir[base] / Path(*package[len(base):].lstrip(".").split(".") if package != base else ())


def test_every_package_folder_is_installed_and_every_listed_package_is_a_folder():
    cfg = _setuptools()
    listed = set(cfg["packages"])
    code = {p for p in listed if p.split(".")[:2] in (["cuebench", "models"], ["cuebench", "sim"])}
    assert code == _code_packages_on_disk(), (sorted(_code_packages_on_disk() - code), sorted(code - _code_packages_on_disk()))
    for p in listed:
        folder = _folder(p, cfg["package-dir"])
        assert folder.is_dir(), f"pyproject.toml lists {p}, but {folder.relative_to(ROOT)} is no folder"
        if p in code:
            assert (folder / "__init__.py").is_file(), f"{p}: no __init__.py in {folder.relative_to(ROOT)}"
    assert not any(p.split(".")[0] in ("models", "sim") for p in listed)   # nothing top-level but cuebench


def _package_parts(path: Path) -> list[str]:
    """The dotted package a file's relative imports start from (for __init__.py, its own folder)."""
    return ["cuebench", *path.relative_to(ROOT).parts[:-1]]


def _imports(path: Path):
    """Every module a file imports, absolute or relative, at module level or inside functions.

    ``from X import a`` gives ``X`` and ``X.a`` (``a`` may be a module); a relative import is
    resolved against the file's package, so ``from ..sim import x`` counts as ``cuebench.sim.x``.
    """
    pkg = _package_parts(path)
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg[: len(pkg) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            yield base
            yield from (f"{base}.{a.name}" for a in node.names if a.name != "*")
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names)


def _room(module: str):
    parts = module.split(".")
    if parts[:2] == ["cuebench", "models"]:
        return "models"
    if parts[:2] == ["cuebench", "sim"]:
        return parts[2] if len(parts) > 2 and parts[2] in ROOMS else "leaf"      # paths, derived, the package
    return None


#: What each room may import: workbench -> loop -> teacher -> world -> robot -> models (leaves: paths, derived).
ALLOWED = {
    "workbench": {"loop", "teacher", "world", "robot", "models", "leaf"},
    "loop": {"teacher", "world", "robot", "models", "leaf"},
    "teacher": {"world", "robot", "models", "leaf"},
    "world": {"robot", "models", "leaf"},
    "robot": {"models", "leaf"},
    "leaf": {"models", "leaf"},
    "models": {"models"},
}


def _code_files(top: str):
    return sorted(p for p in (ROOT / top).rglob("*.py") if "__pycache__" not in p.parts)


def _room_violations(files):
    bad = []
    for path in files:
        rel = path.relative_to(ROOT).parts
        own = "models" if rel[0] == "models" else (rel[1] if rel[1] in ROOMS else "leaf")
        for mod in _imports(path):
            other = _room(mod)
            if other is not None and other != own and other not in ALLOWED[own]:
                bad.append((str(path.relative_to(ROOT)), mod))
    return bad


def test_imports_point_one_way():
    bad = _room_violations(_code_files("sim") + _code_files("models"))
    assert not bad, bad


def models_layers() -> list[str]:
    """The sub-packages of models/ in their import order, as models/__init__.py's docstring lists them."""
    doc = ast.get_docstring(ast.parse(MODELS_INIT.read_text()))
    return re.findall(r"^\d+\. ``(\w+)``", doc, re.M)


def _layer(module: str):
    parts = module.split(".")
    return parts[2] if parts[:2] == ["cuebench", "models"] and len(parts) > 2 else None


def _layer_violations(files, layers):
    bad = []
    for path in files:
        own = path.relative_to(ROOT / "models").parts
        if len(own) < 2:                      # models/__init__.py
            continue
        allowed = set(layers[: layers.index(own[0]) + 1])
        for mod in _imports(path):
            other = _layer(mod)
            if other is not None and other in layers and other not in allowed:
                bad.append((str(path.relative_to(ROOT)), mod))
    return bad


def test_models_docstring_lists_its_subpackages():
    layers = models_layers()
    on_disk = sorted(p.parent.name for p in (ROOT / "models").glob("*/__init__.py"))
    assert sorted(layers) == on_disk and len(set(layers)) == len(layers), (layers, on_disk)
    assert not [p.name for p in (ROOT / "models").glob("*.py") if p.name != "__init__.py"], \
        "a module directly in models/: put it in the sub-package of its job"


def test_models_subpackages_import_one_way():
    """Each sub-package of models/ imports only those listed before it in models/__init__.py."""
    layers = models_layers()
    bad = _layer_violations(_code_files("models"), layers)
    assert not bad, bad


def test_the_import_checks_see_relative_and_function_level_imports(tmp_path, monkeypatch):
    """A planted ``from ...sim import`` in models/ and an upward import between sub-packages are caught."""
    monkeypatch.setitem(globals(), "ROOT", tmp_path)      # the checks read the module-level ROOT
    for rel, text in {"models/__init__.py": MODELS_INIT.read_text(),
                      "models/common/__init__.py": "", "models/common/io.py": "def f():\n    from ..bayesian import bayes\n",
                      "models/cues/__init__.py": "", "models/cues/gaze.py": "from ...sim.teacher import cues\n",
                      "models/cues/fusion.py": "from . import gaze\nfrom ..common import io\n",
                      "models/bayesian/__init__.py": "", "models/bayesian/bayes.py": "from ..cues import fusion\n"}.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    files = _code_files("models")
    assert _room_violations(files) == [("models/cues/gaze.py", "cuebench.sim.teacher"),
                                       ("models/cues/gaze.py", "cuebench.sim.teacher.cues")]
    assert _layer_violations(files, models_layers()) == [("models/common/io.py", "cuebench.models.bayesian"),
                                                         ("models/common/io.py", "cuebench.models.bayesian.bayes")]


def test_models_reads_no_environment_and_knows_no_paths():
    for path in (ROOT / "models").rglob("*.py"):
        text = path.read_text()
        assert "os.environ" not in text and "getenv" not in text, path.name
        assert "data/processed" not in text and "parents[1]" not in text, path.name


@pytest.mark.slow
def test_non_editable_install_imports_and_finds_its_data(tmp_path):
    """`pip install .` (no editable link) into a fresh venv: cuebench.* imports from elsewhere, no top-level
    models/sim, and `cuebench speech` builds its default detector into the per-user data root."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    res = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", str(ROOT)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    deps = sysconfig.get_paths()["purelib"]          # this environment's dependencies, without its cuebench link
    env = {k: v for k, v in os.environ.items() if k not in ("CUEBENCH_DATA", "XDG_DATA_HOME", "PYTHONPATH")}
    env.update(HOME=str(tmp_path / "home"), PYTHONPATH=deps)
    code = ("import importlib.util, cuebench.sim, cuebench.models\n"
            "from cuebench.sim import paths\n"
            "assert importlib.util.find_spec('sim') is None and importlib.util.find_spec('models') is None\n"
            "assert paths.REPO is None and 'site-packages' in cuebench.sim.__file__\n"
            "print(paths.data_root())\n")
    out = subprocess.run([str(py), "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == str(tmp_path / "home" / ".local" / "share" / "cuebench")
    wav = ROOT / "data" / "raw" / "speech" / "heldout" / "neutral" / "n01.wav"
    # the first speech command of a fresh install builds the default detector in the user's data folder
    # (the corpus, its calibration, the HMMs): minutes on a loaded 2-core machine; the timeout only catches a hang
    sp = subprocess.run([str(venv / "bin" / "cuebench"), "speech", str(wav)], capture_output=True, text=True,
                        env=env, cwd=tmp_path, timeout=900)
    assert sp.returncode == 0, sp.stderr[-2000:]
    assert (tmp_path / "home" / ".local" / "share" / "cuebench" / "processed" / "speech_detector.npz").is_file()


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return "cuebench." + ".".join(parts)


def _resolved_imports(path: Path, name: str):
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text())):    # function-level imports count too
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg.split(".")[: len(pkg.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            yield base
            yield from (f"{base}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names)


def test_no_import_circles():
    """No cycle among the project's modules, counting imports inside functions."""
    files = list((ROOT / "sim").rglob("*.py")) + list((ROOT / "models").rglob("*.py"))
    names = {_module_name(p): p for p in files}
    graph = {n: {m for m in _resolved_imports(p, n) if m in names and m != n} for n, p in names.items()}
    for n in list(graph):           # a package's __init__ re-exporting its modules is not a cycle
        graph[n] = {m for m in graph[n] if not m.startswith(n + ".")}
    state, cycles = {}, []

    def visit(n, stack):
        state[n] = 1
        stack.append(n)
        for m in graph[n]:
            if state.get(m) == 1:
                cycles.append(stack[stack.index(m):] + [m])
            elif m not in state:
                visit(m, stack)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [])
    assert not cycles, cycles[:3]
