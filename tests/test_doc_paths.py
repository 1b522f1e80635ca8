"""Every module the README and docs/*.md name exists: each ``kmfjax/...`` path and each dotted
``kmfjax.x.y`` name.

Import-free where it can be: a path is checked by the file or folder it names; a dotted name by the
longest prefix that is a module file (``kmfjax/a/b.py`` or ``kmfjax/a/b/__init__.py``) and the rest
by the names that module defines at its top level (read with ``ast``: functions, classes,
assignments, imports, ``__all__``, and ``kmfjax``'s lazy names); a name found no other way is looked
up by importing the module. ``kmfjax/conf`` is the repository's ``conf/`` (``pyproject.toml``'s
``package-dir``); CHANGELOG.md names the old paths on purpose and is not read.
"""

from __future__ import annotations

import ast
import functools
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: Names that look like modules but are files of a run directory.
NOT_MODULES = {"kmfjax.log"}

# A path starts the token (not ``~/.cache/kmfjax/xla``); a dotted name is not part of a longer word or
# path (``pkg://kmfjax.conf`` is read: Hydra's name of the packaged configs).
PATH = re.compile(r"(?<![\w/.~-])kmfjax/[\w/.]*\w/?")
DOTTED = re.compile(r"(?<![\w.])(?<![\w.]/)kmfjax(?:\.[A-Za-z_]\w*)+")


def _mentions(pattern) -> list[tuple[str, str]]:
    return sorted({(doc.name, m.group(0)) for doc in DOCS for m in pattern.finditer(doc.read_text())})


def _on_disk(rel: str) -> Path:
    """The file or folder of a ``kmfjax/...`` path in this checkout."""
    parts = rel.rstrip("/").split("/")
    if parts[:2] == ["kmfjax", "conf"]:
        return ROOT.joinpath("conf", *parts[2:])
    return ROOT.joinpath(*parts)


def _module_file(parts: list[str]) -> Path | None:
    base = _on_disk("/".join(parts))
    for f in (base.with_suffix(".py"), base / "__init__.py"):
        if f.is_file():
            return f
    return None


@functools.lru_cache(maxsize=None)
def _top_level_names(path: Path) -> frozenset:
    tree = ast.parse(path.read_text())
    names = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                names.update(n.id for n in ast.walk(t) if isinstance(n, ast.Name))
            value = node.value
            if isinstance(value, (ast.List, ast.Tuple)):  # __all__
                names.update(e.value for e in value.elts if isinstance(e, ast.Constant) and isinstance(e.value, str))
            if isinstance(value, ast.Dict):  # kmfjax._LAZY: name -> (module, attribute)
                names.update(k.value for k in value.keys if isinstance(k, ast.Constant) and isinstance(k.value, str))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names.update((a.asname or a.name).split(".")[0] for a in node.names if a.name != "*")
    return frozenset(names)


def _resolves(dotted: str) -> bool:
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        f = _module_file(parts[:cut])
        if f is None:
            continue
        rest = parts[cut:]
        if not rest:
            return True
        if len(rest) == 1 and rest[0] in _top_level_names(f):
            return True
        obj = importlib.import_module(".".join(parts[:cut]))  # an attribute of an attribute, or a star import
        for name in rest:
            if not hasattr(obj, name):
                return False
            obj = getattr(obj, name)
        return True
    return False


@pytest.mark.parametrize("doc, path", _mentions(PATH), ids=lambda v: str(v))
def test_every_kmfjax_path_in_the_docs_exists(doc, path):
    target = _on_disk(path)
    assert target.exists(), f"{doc} names {path}, which is not in the checkout ({target})"
    if path.endswith("/"):
        assert target.is_dir(), f"{doc} names the folder {path}, which is a file"


@pytest.mark.parametrize("doc, name", [m for m in _mentions(DOTTED) if m[1] not in NOT_MODULES], ids=lambda v: str(v))
def test_every_dotted_kmfjax_name_in_the_docs_resolves(doc, name):
    assert _resolves(name), f"{doc} names {name}, which is no module or attribute of kmfjax"


def test_the_checker_refuses_what_does_not_exist():
    assert _resolves("kmfjax.control.registry.register") and _resolves("kmfjax.load")
    assert not _resolves("kmfjax.controller") and not _resolves("kmfjax.control.registry.no_such_name")
    assert _on_disk("kmfjax/conf/config.yaml").is_file() and not _on_disk("kmfjax/engine.py").exists()
    assert [m.group(0) for m in PATH.finditer("`~/.cache/kmfjax/xla` and `kmfjax/sim/plant.py`,")] == [
        "kmfjax/sim/plant.py"]
    assert [m.group(0) for m in DOTTED.finditer("pkg://kmfjax.conf, `kmfjax.app.cli.main`.")] == [
        "kmfjax.conf", "kmfjax.app.cli.main"]


def _tree(text: str) -> list[str]:
    """The paths of docs/architecture.md's module tree (the code block that starts ``kmfjax/``)."""
    block = re.search(r"```\nkmfjax/\n(.*?)```", text, flags=re.S)
    assert block, "docs/architecture.md has no module tree (a code block starting with kmfjax/)"
    paths, stack = [], []
    for line in block.group(1).splitlines():
        m = re.match(r"^((?:│   |    )*)[├└]── (\S+)", line)
        if not m:
            continue  # a description's second line
        depth = len(m.group(1)) // 4
        stack[depth:] = [m.group(2).rstrip("/")]
        paths.append("/".join(["kmfjax", *stack]) + ("/" if m.group(2).endswith("/") else ""))
    return paths


def test_the_architecture_tree_has_one_line_for_every_module_and_no_other():
    listed = _tree((ROOT / "docs" / "architecture.md").read_text())
    missing = [p for p in listed if not _on_disk(p).exists()]
    assert not missing, f"docs/architecture.md's tree lists modules that do not exist: {missing}"
    modules = {str(p.relative_to(ROOT)) for p in (ROOT / "kmfjax").rglob("*.py")}
    unlisted = sorted(modules - set(listed))
    assert not unlisted, f"modules without their line in docs/architecture.md's tree: {unlisted}"
