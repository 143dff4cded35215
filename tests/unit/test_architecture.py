"""Architecture rules that must not erode: the plant and the flight software never import each other
(they meet only in symascent/closedloop.py), and only smath imports both numpy and CasADi for models."""
import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[2] / "symascent"


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            base = "." * node.level + mod
            out.add(base)
            for a in node.names:
                out.add(f"{base}.{a.name}" if mod else "." * node.level + a.name)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def test_plant_and_flight_software_never_import_each_other():
    for f in (PKG / "plant").glob("*.py"):
        mods = imported_modules(f)
        assert not any("fsw" in m for m in mods), (f.name, mods)
        assert not any(m.startswith("..closedloop") for m in mods), f.name
    for f in (PKG / "fsw").glob("*.py"):
        mods = imported_modules(f)
        assert not any("plant" in m for m in mods), (f.name, mods)
        assert not any(m.startswith("..closedloop") for m in mods), f.name


def test_models_do_their_arithmetic_through_smath():
    for sub in ("plant", "fsw"):
        for f in (PKG / sub).glob("*.py"):
            if f.name in ("__init__.py", "params.py", "filtercov.py"):
                continue      # constants / the filter's AD wrapper (builds CasADi Functions on purpose)
            assert "casadi" not in imported_modules(f), f.name
