"""The package as users install it: cuebench.models / cuebench.sim only, raw corpus shipped, imports one way."""
from __future__ import annotations

import ast
import os
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ["workbench", "loop", "teacher", "world", "robot"]


def _packages_on_disk():
    out = set()
    for init in [*(ROOT / "models").rglob("__init__.py"), *(ROOT / "sim").rglob("__init__.py")]:
        out.add("cuebench." + ".".join(init.parent.relative_to(ROOT).parts))
    return out


def test_every_package_folder_is_installed():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    assert _packages_on_disk() <= listed
    assert not any(p.split(".")[0] in ("models", "sim") for p in listed)   # nothing top-level but cuebench


def _imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names)


def _room(module: str):
    parts = module.split(".")
    if parts[:2] == ["cuebench", "models"]:
        return "models"
    if parts[:2] == ["cuebench", "sim"] and len(parts) > 2:
        return parts[2] if parts[2] in ROOMS else "leaf"      # paths, derived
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


def test_imports_point_one_way():
    bad = []
    for path in list((ROOT / "sim").rglob("*.py")) + list((ROOT / "models").rglob("*.py")):
        rel = path.relative_to(ROOT).parts
        own = "models" if rel[0] == "models" else (rel[1] if rel[1] in ROOMS else "leaf")
        for mod in _imports(path):
            other = _room(mod)
            if other is not None and other != own and other not in ALLOWED[own]:
                bad.append((str(path.relative_to(ROOT)), mod))
    assert not bad, bad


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
    sp = subprocess.run([str(venv / "bin" / "cuebench"), "speech", str(wav)], capture_output=True, text=True,
                        env=env, cwd=tmp_path, timeout=300)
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
