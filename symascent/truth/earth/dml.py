"""Reader for DAVE-ML (ANSI/AIAA S-119) model files, using ``xml.etree`` only.

Supported (everything the NESC cannonball, brick and two-stage models use):

* ``variableDef`` with ``initialValue`` (constants), ``isInput``/``isOutput`` flags and a
  ``calculation`` in content MathML: ``apply`` of ``plus``, ``minus`` (unary and binary),
  ``times``, ``divide``, ``power``, ``abs``, ``sin``/``cos``/``tan``, ``exp``/``ln``, ``max``/``min``,
  the relations ``gt``, ``lt``, ``geq``, ``leq``, ``eq``, ``neq``, ``and``/``or``/``not`` and
  ``piecewise`` (``piece``/``otherwise``, via an ``sm.if_else`` chain), with ``ci``/``cn`` leaves;
* ``breakpointDef``/``bpVals``; ``griddedTableDef`` (top level, referenced by ``griddedTableRef``,
  or inline in a ``functionDefn``); ``function`` with ``independentVarRef`` (``min``/``max``
  clamping) and ``dependentVarRef``.

Anything else inside a calculation or function raises :class:`DmlError` naming the element.
Models evaluate on floats, numpy and CasADi symbols alike (``DmlModel.evaluate``); tables are
:class:`symascent.truth.earth.tables.Table` interpolants (linear, as S-119 specifies, or 'bspline').
"""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

from symascent.math import smath as sm
from symascent.truth.earth.tables import Table

_NUM = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


class DmlError(ValueError):
    """Unsupported or inconsistent DAVE-ML construct."""


def _local(tag: str) -> str:
    return tag.split("}", 1)[-1]


def _numbers(text: str) -> list[float]:
    return [float(x) for x in _NUM.findall(re.sub(r"<!--.*?-->", "", text or "", flags=re.DOTALL))]


def _children(el):
    return [c for c in el if isinstance(c.tag, str)]


@dataclass
class VariableDef:
    var_id: str
    name: str
    units: str
    initial: float | None
    calc: object | None          # the MathML <math> element
    is_input: bool
    is_output: bool


@dataclass
class FunctionDef:
    name: str
    inputs: list[str]
    output: str
    table: Table


@dataclass
class DmlModel:
    path: str
    name: str
    variables: dict[str, VariableDef] = field(default_factory=dict)
    functions: dict[str, FunctionDef] = field(default_factory=dict)   # keyed by output varID

    @property
    def inputs(self) -> list[str]:
        return [v.var_id for v in self.variables.values() if v.is_input]

    @property
    def outputs(self) -> list[str]:
        return [v.var_id for v in self.variables.values() if v.is_output]

    def by_name(self, name: str) -> str:
        """varID of a variable given its ``name`` attribute (or the varID itself)."""
        if name in self.variables:
            return name
        for v in self.variables.values():
            if v.name == name:
                return v.var_id
        raise KeyError(f"{self.path}: no variable named {name!r}")

    def evaluate(self, inputs: dict, wanted=None) -> dict:
        """Values of ``wanted`` (default: all outputs) given the inputs (by varID or name)."""
        vals = {self.by_name(k): v for k, v in inputs.items()}
        missing = [i for i in self.inputs if i not in vals]
        out = {}
        for key in (wanted or self.outputs):
            vid = self.by_name(key)
            out[key] = self._value(vid, vals, missing, ())
        return out

    def _value(self, vid, vals, missing, stack):
        if vid in vals:
            return vals[vid]
        if vid in stack:
            raise DmlError(f"{self.path}: circular definition through {vid!r}")
        if vid not in self.variables:
            raise DmlError(f"{self.path}: reference to undefined variable {vid!r}")
        var = self.variables[vid]

        def get(ref):
            return self._value(ref, vals, missing, stack + (vid,))

        if vid in self.functions:
            f = self.functions[vid]
            val = f.table(*[get(i) for i in f.inputs])
        elif var.calc is not None:
            val = _eval_math(var.calc, get, self.path)
        elif var.initial is not None:
            val = var.initial
        elif vid in missing:
            raise DmlError(f"{self.path}: input {vid!r} ({var.name}) was not given")
        else:
            raise DmlError(f"{self.path}: variable {vid!r} has no value, calculation or table")
        vals[vid] = val
        return val


def _eval_math(math_el, get, path):
    kids = _children(math_el)
    if len(kids) != 1:
        raise DmlError(f"{path}: <math> must hold exactly one expression")
    return _expr(kids[0], get, path)


def _relation(op, a, b):
    return {"gt": a > b, "lt": a < b, "geq": a >= b, "leq": a <= b,
            "eq": a == b, "neq": a != b}[op]


_UNARY = {"abs": sm.fabs, "sin": sm.sin, "cos": sm.cos, "tan": sm.tan, "exp": sm.exp, "ln": sm.log}


def _expr(el, get, path):
    tag = _local(el.tag)
    if tag == "ci":
        return get(el.text.strip())
    if tag == "cn":
        return float(el.text.strip())
    if tag == "piecewise":
        return _piecewise(el, get, path)
    if tag != "apply":
        raise DmlError(f"{path}: unsupported MathML element <{tag}>")
    kids = _children(el)
    op = _local(kids[0].tag)
    if op == "piecewise":
        return _piecewise(kids[0], get, path)
    args = [_expr(k, get, path) for k in kids[1:]]
    if op == "plus":
        return _fold(lambda a, b: a + b, args)
    if op == "times":
        return _fold(lambda a, b: a * b, args)
    if op == "minus":
        return -args[0] if len(args) == 1 else args[0] - args[1]
    if op == "divide":
        return args[0] / args[1]
    if op == "power":
        return args[0] ** args[1]
    if op in _UNARY and len(args) == 1:
        return _UNARY[op](args[0])
    if op in ("max", "min"):
        f = sm.fmax if op == "max" else sm.fmin
        return _fold(f, args)
    if op in ("gt", "lt", "geq", "leq", "eq", "neq"):
        return _relation(op, args[0], args[1])
    if op in ("and", "or"):
        comb = (lambda a, b: sm.if_else(a, b, 0.0)) if op == "and" else \
            (lambda a, b: sm.if_else(a, 1.0, b))
        return _fold(comb, args)
    if op == "not":
        return sm.if_else(args[0], 0.0, 1.0)
    raise DmlError(f"{path}: unsupported MathML operator <{op}/>")


def _fold(f, args):
    out = args[0]
    for a in args[1:]:
        out = f(out, a)
    return out


def _piecewise(el, get, path):
    pieces, otherwise = [], None
    for k in _children(el):
        t = _local(k.tag)
        if t == "piece":
            v, c = _children(k)
            pieces.append((v, c))
        elif t == "otherwise":
            otherwise = _children(k)[0]
        else:
            raise DmlError(f"{path}: unsupported element <{t}> in <piecewise>")
    if otherwise is None:
        raise DmlError(f"{path}: <piecewise> without <otherwise> is not supported")
    out = _expr(otherwise, get, path)
    for v, c in reversed(pieces):           # first true piece wins
        out = sm.if_else(_expr(c, get, path), _expr(v, get, path), out)
    return out


def _read_table(gt, bps, path, method):
    refs = []
    for k in _children(gt):
        t = _local(k.tag)
        if t == "breakpointRefs":
            refs = [b.get("bpID") for b in _children(k)]
        elif t not in ("dataTable", "description", "provenance", "provenanceRef",
                       "uncertainty"):
            raise DmlError(f"{path}: unsupported element <{t}> in <griddedTableDef>")
    data = _numbers(next(k for k in _children(gt) if _local(k.tag) == "dataTable").text)
    grid = [bps[r] for r in refs]
    n = 1
    for g in grid:
        n *= len(g)
    if n != len(data):
        raise DmlError(f"{path}: table {gt.get('gtID')} has {len(data)} values for a {n}-point grid")
    return Table(gt.get("gtID") or gt.get("name") or "table", grid, data, method)


def _read_function(fn, bps, tables, path, method):
    ins, out, table = [], None, None
    for k in _children(fn):
        t = _local(k.tag)
        if t == "independentVarRef":
            ins.append(k.get("varID"))
            if k.get("extrapolate", "neither") != "neither":
                raise DmlError(f"{path}: extrapolate={k.get('extrapolate')!r} is not supported")
        elif t == "dependentVarRef":
            out = k.get("varID")
        elif t == "functionDefn":
            for d in _children(k):
                td = _local(d.tag)
                if td == "griddedTableDef":
                    table = _read_table(d, bps, path, method)
                elif td == "griddedTableRef":
                    table = tables[d.get("gtID")]
                else:
                    raise DmlError(f"{path}: unsupported element <{td}> in <functionDefn>")
        elif t in ("independentVarPts", "dependentVarPts"):
            raise DmlError(f"{path}: simple tables <{t}> are not supported")
        elif t not in ("description", "provenance", "provenanceRef"):
            raise DmlError(f"{path}: unsupported element <{t}> in <function>")
    if out is None or table is None or len(ins) != table.ndim:
        raise DmlError(f"{path}: function {fn.get('name')!r} is incomplete")
    return FunctionDef(fn.get("name"), ins, out, table)


def _read_variable(v):
    calc = None
    for k in _children(v):
        if _local(k.tag) == "calculation":
            calc = next(m for m in _children(k) if _local(m.tag) == "math")
    init = v.get("initialValue")
    flags = {_local(k.tag) for k in _children(v)}
    return VariableDef(v.get("varID"), v.get("name"), v.get("units", ""),
                       float(init) if init is not None else None, calc,
                       "isInput" in flags, "isOutput" in flags)


_IGNORED_TOP = {"fileHeader", "checkData"}


def load(path: str, method: str = "linear") -> DmlModel:
    """Parse a DAVE-ML file into a :class:`DmlModel` (tables as ``method`` interpolants)."""
    root = ET.parse(path).getroot()
    if _local(root.tag) != "DAVEfunc":
        raise DmlError(f"{path}: root element is <{_local(root.tag)}>, expected <DAVEfunc>")
    hdr = next((k for k in _children(root) if _local(k.tag) == "fileHeader"), None)
    model = DmlModel(path, hdr.get("name", path) if hdr is not None else path)
    bps, tables = {}, {}
    kids = _children(root)
    for el in kids:                     # pass 1: breakpoints (may follow their users)
        if _local(el.tag) == "breakpointDef":
            bps[el.get("bpID")] = _numbers(el.findtext("{*}bpVals"))
    for el in kids:                     # pass 2: shared tables
        if _local(el.tag) == "griddedTableDef":
            tables[el.get("gtID")] = _read_table(el, bps, path, method)
    for el in kids:
        t = _local(el.tag)
        if t == "variableDef":
            v = _read_variable(el)
            model.variables[v.var_id] = v
        elif t == "function":
            f = _read_function(el, bps, tables, path, method)
            model.functions[f.output] = f
        elif t not in _IGNORED_TOP | {"breakpointDef", "griddedTableDef"}:
            raise DmlError(f"{path}: unsupported top-level element <{t}>")
    return model
