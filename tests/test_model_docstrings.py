"""Every public function and class of ``cuebench.models`` says what it takes and gives (numpydoc).

Each has a docstring; one that takes arguments or returns a value has a Parameters or Returns
section, which names every argument and no other.

Read from the source with :mod:`ast`, so nothing is imported (numba kernels stay uncompiled).
Public: a name not starting with ``_``, defined at the module's top level, listed in ``__all__``
when the module has one; for a public class also its public methods (properties excepted: their
docstring describes the attribute).
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

MODELS = Path(__file__).resolve().parents[1] / "models"
SECTION = re.compile(r"^(Parameters|Returns|Yields)\n-{3,}$", re.M)
MAX_MODULE_DOC_LINES = 20


def _all_names(tree: ast.Module) -> set | None:
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets):
            return {e.value for e in node.value.elts}
    return None


def _is_property(fn: ast.FunctionDef) -> bool:
    return any(isinstance(d, ast.Name) and d.id in ("property", "cached_property") for d in fn.decorator_list)


def _is_dataclass(cls: ast.ClassDef) -> bool:
    return any("dataclass" in ast.unparse(d) for d in cls.decorator_list)


def _arguments(fn: ast.FunctionDef) -> list[str]:
    a = fn.args
    names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
    if names and names[0] in ("self", "cls"):
        names = names[1:]
    names += [f"*{a.vararg.arg}"] if a.vararg else []
    names += [f"**{a.kwarg.arg}"] if a.kwarg else []
    return names


def _returns_something(fn: ast.FunctionDef) -> bool:
    own = [n for n in ast.walk(fn) if n is not fn and isinstance(n, (ast.FunctionDef, ast.Lambda, ast.ClassDef))]
    nested = {id(m) for n in own for m in ast.walk(n)}
    for node in ast.walk(fn):
        if id(node) in nested:
            continue
        if isinstance(node, (ast.Yield, ast.YieldFrom)):
            return True
        if isinstance(node, ast.Return) and node.value is not None and not (
                isinstance(node.value, ast.Constant) and node.value.value is None):
            return True
    return False


def _class_arguments(cls: ast.ClassDef) -> list[str]:
    init = next((n for n in cls.body if isinstance(n, ast.FunctionDef) and n.name == "__init__"), None)
    if init is not None:
        return _arguments(init)
    if _is_dataclass(cls):
        return [n.target.id for n in cls.body if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)
                and not ast.unparse(n.annotation).startswith("ClassVar")]
    bases = [ast.unparse(b) for b in cls.bases]
    return ["message"] if any(b.endswith(("Error", "Exception")) for b in bases) else []


def _documented_parameters(doc: str) -> list[str]:
    """Names in the docstring's Parameters section (``a``, ``a, b : type``, ``**kwargs``)."""
    m = re.search(r"^Parameters\n-{3,}\n(.*?)(?=^\w[\w ]*\n-{3,}$|\Z)", doc, re.M | re.S)
    if m is None:
        return []
    names = []
    for line in m.group(1).splitlines():
        if line and not line[0].isspace():
            head = line.split(" : ")[0].rstrip(" :")
            names += [n.strip() for n in head.split(",") if n.strip()]
    return names


def _module_files():
    """Every module of ``cuebench.models`` and its sub-packages."""
    return sorted(p for p in MODELS.rglob("*.py") if "__pycache__" not in p.parts)


def _module(path: Path) -> str:
    """``mixtures/gmm.py`` -> ``mixtures.gmm`` (relative to models/)."""
    return ".".join(path.relative_to(MODELS).with_suffix("").parts)


def public_definitions():
    """(module, qualified name, node, arguments, returns something) for every public definition."""
    for path in _module_files():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        listed = _all_names(tree)
        for node in tree.body:
            if not isinstance(node, (ast.FunctionDef, ast.ClassDef)) or node.name.startswith("_"):
                continue
            if listed is not None and node.name not in listed:
                continue
            if isinstance(node, ast.FunctionDef):
                yield _module(path), node.name, node, _arguments(node), _returns_something(node)
                continue
            yield _module(path), node.name, node, _class_arguments(node), False
            for m in node.body:
                if isinstance(m, ast.FunctionDef) and not m.name.startswith("_") and not _is_property(m):
                    yield _module(path), f"{node.name}.{m.name}", m, _arguments(m), _returns_something(m)


DEFINITIONS = list(public_definitions())


def test_the_walk_finds_the_models_public_interface():
    names = {f"{mod}.{q}" for mod, q, *_ in DEFINITIONS}
    assert {"mixtures.gmm.GMM", "mixtures.gmm.GMM.fit", "mixtures.em.fit_mixture", "mixtures.frames.fuse_frames",
            "mixtures.skill.SkillModel.generalize", "cues.prosody.StreamingDetector.push",
            "success_analysis.success.fit_success", "bayesian.bayes.fit_envelope"} <= names
    assert not any(q.split(".")[-1].startswith("_") for q in names)
    assert "kernels.envelope_kernel.expand_into" not in names        # not in that module's __all__
    assert len(DEFINITIONS) > 200


@pytest.mark.parametrize("module, name, node, arguments, returns",
                         DEFINITIONS, ids=[f"{m}.{q}" for m, q, *_ in DEFINITIONS])
def test_public_definition_has_numpydoc_sections(module, name, node, arguments, returns):
    doc = ast.get_docstring(node)
    assert doc, f"models/{module.replace('.', '/')}.py: {name} has no docstring"
    if arguments or returns:
        assert SECTION.search(doc), (f"models/{module.replace('.', '/')}.py: {name} takes {arguments or 'nothing'}"
                                     f"{' and returns a value' if returns else ''} but its docstring has no "
                                     "Parameters/Returns section")
    documented = {p.lstrip("*") for p in _documented_parameters(doc)}
    stale = sorted(documented - {a.lstrip("*") for a in arguments})
    assert not stale, f"models/{module.replace('.', '/')}.py: {name} documents parameters it does not take: {stale}"
    missing = [a for a in arguments if a.lstrip("*") not in documented]
    assert not missing, f"models/{module.replace('.', '/')}.py: {name} does not document its parameters {missing}"


@pytest.mark.parametrize("path", _module_files(), ids=_module)
def test_module_docstring_is_a_few_lines(path):
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")))
    assert doc, f"{_module(path)}: no module docstring"
    assert len(doc.splitlines()) <= MAX_MODULE_DOC_LINES, (
        f"{_module(path)}: module docstring of {len(doc.splitlines())} lines; say what the module is for in a few "
        "and put reference material in the function docstrings or docs/")


def test_documented_parameters_parser():
    doc = ("Fit.\n\nParameters\n----------\nX : ndarray\n    Data.\na, b : int\n**kwargs\n    More.\n\n"
           "Returns\n-------\ny : int\n")
    assert _documented_parameters(doc) == ["X", "a", "b", "**kwargs"]
