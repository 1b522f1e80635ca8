"""The import-layer contract: each layer of ``kmfjax`` imports only the layers below it.

Read from the source with ``ast`` (every ``import`` and ``from ... import`` of a ``kmfjax`` module,
at any depth of a function, lazy imports included; ``if TYPE_CHECKING:`` blocks are not imports at
run time and are left out), so a violation is found without importing anything. The layers and
what sits beside them are documented in ``docs/architecture.md``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "kmfjax"

#: Bottom to top, a level at a time: a module may import its own layer and the levels below its own.
#: ``control`` and ``sim`` are siblings over ``dq``: neither imports the other.
LEVELS = (("dq",), ("control", "sim"), ("engine",), ("analysis",), ("app",))
LAYERS = tuple(unit for level in LEVELS for unit in level)
def _rank_of(unit: str) -> int:
    return next(i for i, level in enumerate(LEVELS) if unit in level)


#: Private helpers every layer may use (JAX and Hydra private APIs; XLA flags set at import; where the configs are).
BASE = ("_compat", "_xla_flags", "_config_paths", "_choices")
#: Beside the layers: ``online`` (a controller in a real loop: may use the layers up to ``engine``),
#: ``reference`` (the independent sequential reference: tests only; it imports no layer) and ``mocap``
#: (poses from a motion-capture system for ``online``; it imports no layer). The highest level each may
#: import; -1: no layer.
BESIDE = {"online": _rank_of("engine"), "reference": -1, "mocap": -1}
MAX_LINES = 400

#: Inside ``app`` (every module under ``kmfjax/app/``, its subpackages included, is of the layer ``app``),
#: bottom to top: what a run is configured by (``config``), what it leaves on disk (``store``), how one
#: looks at it (``view``). A subpackage imports its own and those below it; the modules at the top of
#: ``app`` (``APP_TOP``: the run loop and the command line that tie them) may import all of them.
APP_LEVELS = ("config", "store", "view")
APP_TOP = ("cells", "cli", "demo", "experiment", "gpu_slots")


def _modules():
    return sorted(p for p in PKG.rglob("*.py"))


def _unit(path: Path) -> str:
    """The first part of the module's dotted name under ``kmfjax`` (its layer or top-level module)."""
    rel = path.relative_to(PKG).with_suffix("").parts
    return "__init__" if rel == ("__init__",) else rel[0]


def _name(path: Path) -> str:
    rel = path.relative_to(PKG).with_suffix("").parts
    return ".".join(("kmfjax", *[p for p in rel if p != "__init__"]))


def _type_checking(node) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _imports(path: Path) -> list[tuple[int, str]]:
    """``(line, dotted kmfjax module)`` of every import in ``path`` (relative imports resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = _name(path).split(".") if path.name == "__init__.py" else _name(path).split(".")[:-1]
    out = []

    def visit(node):
        if isinstance(node, ast.If) and _type_checking(node):
            for n in node.orelse:
                visit(n)
            return
        if isinstance(node, ast.Import):
            out.extend((node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "kmfjax")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] == "kmfjax":
                # ``from kmfjax.x import y``: y may be a module of x
                out.extend((node.lineno, f"{mod}.{a.name}") for a in node.names)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return out


def _rank(unit: str) -> int | None:
    """The level of a layer (``None``: not a layer)."""
    return _rank_of(unit) if unit in LAYERS else None


def _allowed(src: str, target: str) -> bool:
    parts = target.split(".")
    if len(parts) == 1:  # ``import kmfjax``: only the top level and the modules beside the layers
        return src in ("__init__", *BESIDE)
    dst = parts[1]
    if dst in BASE or dst == "__version__":
        return True
    if src == "__init__":
        return True  # the curated surface re-exports every layer
    if src == dst:
        return True
    if src in BASE:
        return False
    if dst in BESIDE:
        return False  # nothing in the library depends on online or the test reference
    if dst not in LAYERS:  # a name of the top level (``from kmfjax import dq`` is the layer dq)
        return False
    if src in BESIDE:
        return _rank(dst) <= BESIDE[src]
    limit = _rank(src)
    return limit is not None and _rank(dst) < limit


def test_every_module_belongs_to_a_layer_or_is_named_beside_them():
    units = {_unit(p) for p in _modules()}
    assert units <= {"__init__", *LAYERS, *BASE, *BESIDE}, sorted(units - {"__init__", *LAYERS, *BASE, *BESIDE})


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PKG)))
def test_imports_point_down_the_layers(path):
    src = _unit(path)
    bad = [f"line {line}: {target}" for line, target in _imports(path) if not _allowed(src, target)]
    assert not bad, f"{_name(path)} ({src}) imports above its layer: {bad}"


def test_the_contract_catches_an_upward_import(tmp_path):
    """The checker itself: a control module importing the engine is refused; a lazy import too."""
    pkg = tmp_path / "kmfjax" / "control"
    pkg.mkdir(parents=True)
    f = pkg / "bad.py"
    f.write_text("import jax\n\ndef g():\n    from kmfjax.engine import rollout\n    return rollout\n")
    global PKG
    old = PKG
    PKG = tmp_path / "kmfjax"
    try:
        assert _imports(f) == [(4, "kmfjax.engine.rollout")]
        assert not _allowed(_unit(f), "kmfjax.engine.rollout")
        assert _allowed(_unit(f), "kmfjax.dq")
        assert not _allowed("sim", "kmfjax.control.episode") and not _allowed("control", "kmfjax.sim.plant")
        assert _allowed("engine", "kmfjax.sim.plant") and _allowed("online", "kmfjax.engine.rollout")
        assert not _allowed("online", "kmfjax.analysis.stats")
    finally:
        PKG = old


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PKG)))
def test_modules_are_small_or_say_why(path):
    """At most 400 lines, unless the module's docstring says why it is longer ("Longer than ...")."""
    lines = len(path.read_text().splitlines())
    if lines <= MAX_LINES:
        return
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    assert f"Longer than {MAX_LINES} lines" in doc, f"{_name(path)} has {lines} lines and no reason in its docstring"


def _app_group(path: Path) -> str | None:
    """The subpackage of ``app`` that ``path`` is in, ``"top"`` for a module at the top of ``app``
    (``app/__init__.py`` included), ``None`` outside ``app``."""
    rel = path.relative_to(PKG).with_suffix("").parts
    if rel[0] != "app":
        return None
    return rel[1] if len(rel) > 2 else "top"


def _app_allowed(group: str, target: str) -> bool:
    """May a module of ``group`` (a subpackage of ``app``, or ``"top"``) import ``target``?"""
    parts = target.split(".")
    if parts[:2] != ["kmfjax", "app"] or group == "top":
        return True  # the layer contract above judges imports from outside app
    if len(parts) == 2 or parts[2] not in APP_LEVELS:  # ``kmfjax.app`` itself, or a module at its top
        return False
    return APP_LEVELS.index(parts[2]) <= APP_LEVELS.index(group)


def _app_modules():
    return [p for p in _modules() if _app_group(p) is not None]


def test_every_app_module_is_in_a_subpackage_or_named_at_the_top():
    assert {_unit(p) for p in _app_modules()} == {"app"}  # the subpackages are of the layer app
    groups = {_app_group(p) for p in _app_modules()}
    assert groups == {"top", *APP_LEVELS}, sorted(groups)
    top = {p.stem for p in _app_modules() if _app_group(p) == "top"} - {"__init__"}
    assert top == set(APP_TOP), sorted(top ^ set(APP_TOP))
    for group in APP_LEVELS:
        assert (PKG / "app" / group / "__init__.py").is_file(), group


@pytest.mark.parametrize("path", _app_modules(), ids=lambda p: str(p.relative_to(PKG)))
def test_app_subpackages_import_down(path):
    """config imports no other part of app; store only config; view config and store; none the top."""
    group = _app_group(path)
    bad = [f"line {line}: {target}" for line, target in _imports(path) if not _app_allowed(group, target)]
    assert not bad, f"{_name(path)} (app/{group}) imports above its place in app: {bad}"


@pytest.mark.parametrize("path", [p for p in _app_modules() if p.name == "__init__.py"],
                         ids=lambda p: str(p.relative_to(PKG)))
def test_app_packages_import_nothing(path):
    """``app`` and its subpackages are docstrings only, so ``import kmfjax.app.<group>`` stays light."""
    tree = ast.parse(path.read_text())
    imports = [n.lineno for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))
               and not (isinstance(n, ast.ImportFrom) and n.module == "__future__")]
    assert not imports and ast.get_docstring(tree), f"{_name(path)}: imports at lines {imports}, or no docstring"


def test_the_app_contract_catches_an_upward_import():
    """The checker itself: config may not import a viewer or the store, store no viewer, none the run loop."""
    assert not _app_allowed("config", "kmfjax.app.view.show")
    assert not _app_allowed("config", "kmfjax.app.store.run_store")
    assert not _app_allowed("store", "kmfjax.app.view.render")
    assert not _app_allowed("view", "kmfjax.app.experiment") and not _app_allowed("store", "kmfjax.app.cli")
    assert not _app_allowed("view", "kmfjax.app")
    assert _app_allowed("store", "kmfjax.app.config.plan") and _app_allowed("view", "kmfjax.app.store.results")
    assert _app_allowed("view", "kmfjax.app.view.render_tdcr") and _app_allowed("top", "kmfjax.app.view.show")
    assert _app_allowed("config", "kmfjax.sim.targets")  # below app: the layer contract's to judge


#: The plant's modes. Outside the plant modes' own modules (``kmfjax/sim/plants/``) no code names one: the rest of
#: the house asks the mode (``Plant.kind``: ``settles``, ``command_is_pose``, ``trace_columns``, ...), so a new mode
#: is a module of its own.
PLANT_MODES = {"kinematic", "dynamic", "pulse", "quasistatic"}
PLANT_MODULES = {f"sim/plants/{m}.py" for m in PLANT_MODES}


def _mode_strings(path: Path) -> list[int]:
    """Lines of ``path`` with a string constant that is a plant mode, docstrings left out."""
    tree = ast.parse(path.read_text())
    docs = {id(n.body[0].value) for n in ast.walk(tree)
            if isinstance(n, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and n.body
            and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    return [n.lineno for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and n.value in PLANT_MODES and id(n) not in docs]


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PKG)))
def test_no_module_but_the_plants_names_a_plant_mode(path):
    if str(path.relative_to(PKG)) in PLANT_MODULES:
        assert _mode_strings(path), "a mode's module names its mode"  # the checker still finds them
        return
    assert not _mode_strings(path), f"{_name(path)} names a plant mode at lines {_mode_strings(path)}"
