"""Architecture rules that must not erode (checked on the source with ``ast``, nothing is imported).

* ``symascent/math`` imports nothing else of symascent;
* ``truth`` (the plant) and ``fsw`` (the flight software) never import each other, nor
  ``symascent.closedloop`` (they meet only there); ``fsw`` reads no truth data;
* ``lincov`` and ``montecarlo`` never import each other;
* nothing outside ``cli/`` and ``plotting/`` imports ``symascent.cli`` or ``symascent.plotting``;
* no private name (``_x``) is imported across modules;
* no module in ``symascent/`` is over 600 lines;
* the models do their arithmetic through ``smath`` (no CasADi import in truth/fsw models).

Every glob is guarded against matching nothing (a renamed folder must not make a rule pass vacuously).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[2] / "symascent"
MAX_LINES = 600

#: rule → files breaking it today (refactor in flight, issue 10); each backs a strict xfail below


def files(sub: str = "") -> list[Path]:
    out = sorted((PKG / sub).rglob("*.py"))
    assert out, f"no Python files under {PKG / sub}: the rule would pass vacuously"
    return out


def rel(f: Path) -> str:
    return str(f.relative_to(PKG.parent))


def module_name(f: Path) -> str:
    parts = list(f.relative_to(PKG.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(f: Path) -> list[tuple[str, list[str]]]:
    """(absolute module, imported names) for every import statement anywhere in the file (including the
    ones inside functions); relative imports are resolved against the file's package."""
    tree = ast.parse(f.read_text())
    pkg = module_name(f) if f.name == "__init__.py" else module_name(f).rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((mod, [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            out.extend((a.name, []) for a in node.names)
    return out


def imported_modules(f: Path) -> set[str]:
    """Every module the file imports, including ``from a import b`` as both ``a`` and ``a.b``."""
    out = set()
    for mod, names in imports(f):
        out.add(mod)
        out.update(f"{mod}.{n}" for n in names)
    return out


def touches(mods: set[str], package: str) -> set[str]:
    return {m for m in mods if m == package or m.startswith(package + ".")}


def violations_of(rule: str) -> dict[str, object]:
    out = {}
    if rule == "lincov_montecarlo":
        for a, b in (("lincov", "montecarlo"), ("montecarlo", "lincov")):
            for f in files(a):
                bad = touches(imported_modules(f), f"symascent.{b}")
                if bad:
                    out[rel(f)] = sorted(bad)
    elif rule == "cli_plotting":
        for f in files():
            r = f.relative_to(PKG)
            if r.parts[0] in ("cli", "plotting") or r == Path("__main__.py"):   # __main__ is the CLI entry
                continue
            mods = imported_modules(f)
            bad = touches(mods, "symascent.cli") | touches(mods, "symascent.plotting")
            if bad:
                out[rel(f)] = sorted(bad)
    elif rule == "private_imports":
        for f in files():
            bad = [f"{mod}.{n}" for mod, names in imports(f) for n in names
                   if n.startswith("_") and not n.startswith("__")]
            if bad:
                out[rel(f)] = bad
    elif rule == "module_size":
        for f in files():
            n = len(f.read_text().splitlines())
            if n > MAX_LINES:
                out[rel(f)] = n
    elif rule == "one_walk":
        # stepping a flight through time = a `while` loop whose body calls a step map; only the Walker does it
        for f in files():
            if rel(f) in WALKERS:
                continue
            for node in ast.walk(ast.parse(f.read_text())):
                if isinstance(node, ast.While) and any(_calls_a_step(c) for c in ast.walk(node)):
                    out[rel(f)] = f"line {node.lineno}: a time-stepping loop outside the Walker"
    elif rule == "one_engine":
        # the covariance algebra: the square-root update (QR) and the backward sweep over an op list
        for f in files():
            if rel(f) in ENGINES:
                continue
            src = f.read_text()
            tree = ast.parse(src)
            for node in ast.walk(tree):
                if isinstance(node, ast.Attribute) and node.attr == "qr":
                    out[rel(f)] = f"line {node.lineno}: a QR (square-root covariance update) outside the engine"
                if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "range"
                        and len(node.args) == 3 and ast.unparse(node.args[2]) == "-1"
                        and "ops" in ast.unparse(node.args[0])):
                    out[rel(f)] = f"line {node.lineno}: a backward sweep over an op list outside the engine"
    else:  # pragma: no cover
        raise KeyError(rule)
    return out


#: the one forward walk, and the one propagation engine (issue 10)
WALKERS = {"symascent/closedloop/flight.py"}
ENGINES = {"symascent/lincov/engine.py"}


def _calls_a_step(node) -> bool:
    if not isinstance(node, ast.Call):
        return False
    f = node.func
    name = f.attr if isinstance(f, ast.Attribute) else (f.id if isinstance(f, ast.Name) else "")
    args = " ".join(ast.unparse(a) for a in node.args)
    return name in ("step", "step1", "map1") or name.startswith("step_") or "step_h" in args or "step_" in args


# -- rules that hold today ---------------------------------------------------------------------------

def test_math_imports_nothing_else_of_symascent():
    for f in files("math"):
        bad = {m for m in touches(imported_modules(f), "symascent") if not m.startswith("symascent.math")}
        assert not bad, (rel(f), bad)


def test_truth_and_flight_software_never_import_each_other_nor_the_closed_loop():
    for f in files("truth"):
        mods = imported_modules(f)
        assert not touches(mods, "symascent.fsw"), rel(f)
        assert not touches(mods, "symascent.closedloop"), rel(f)
    for f in files("fsw"):
        mods = imported_modules(f)
        assert not touches(mods, "symascent.truth"), (rel(f), "the flight software reads no truth data")
        assert not touches(mods, "symascent.closedloop"), rel(f)


def test_models_do_their_arithmetic_through_smath():
    for sub in ("truth", "fsw"):
        for f in files(sub):
            if f.name in ("__init__.py", "params.py", "filtercov.py", "sixdof.py", "tables.py"):
                continue      # constants / AD wrappers that build CasADi Functions or interpolants on purpose
            assert "casadi" not in imported_modules(f), rel(f)


def test_the_walk_and_engine_rules_see_what_they_must(tmp_path):
    """The one-walk and one-engine detectors are not vacuous: they flag the Walker's and the engine's own
    code when those files are not exempt."""
    WALKERS.discard("symascent/closedloop/flight.py")
    ENGINES.discard("symascent/lincov/engine.py")
    try:
        assert "symascent/closedloop/flight.py" in violations_of("one_walk")
        assert "symascent/lincov/engine.py" in violations_of("one_engine")
    finally:
        WALKERS.add("symascent/closedloop/flight.py")
        ENGINES.add("symascent/lincov/engine.py")


def test_the_import_parser_sees_what_it_must():
    """The checks above are not vacuous: the parser finds imports that are known to exist."""
    assert "symascent.math.smath" in imported_modules(PKG / "math" / "quaternion.py")
    assert "symascent.fsw.params.FswParams" in imported_modules(PKG / "fsw" / "peg.py")
    assert touches(imported_modules(PKG / "closedloop" / "assembly.py"), "symascent.truth")
    assert touches(imported_modules(PKG / "closedloop" / "assembly.py"), "symascent.fsw")


# -- rules with files in breach today: the rest of the package is held to them ------------------------

RULES = ("lincov_montecarlo", "cli_plotting", "private_imports", "module_size", "one_walk", "one_engine")


@pytest.mark.parametrize("rule", RULES)
def test_rule_holds(rule):
    v = violations_of(rule)
    assert not v, f"{rule}: {v}"
