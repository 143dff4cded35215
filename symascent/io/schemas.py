"""The ``--json`` contract of every command as JSON Schema (design notes §5), shipped with the package.

``load_schema(kind)`` returns the schema of ``symascent KIND --json`` (``nominal``, ``lincov``,
``montecarlo``, ``compare``, ``budget``, ``size``, ``sweep``; ``nominal_open_loop`` is ``symascent nominal --json``
of an open-loop vehicle such as ``--case nesc_two_stage``; ``common`` holds the shared definitions the others
reference).  ``validate(kind, obj)`` checks an object against it with the ``jsonschema`` package (the
``test`` extra) and adds the two checks JSON Schema cannot express: every number is finite, and every
``[x, y, z, rss]`` array has rss = √(x² + y² + z²).  It raises ``jsonschema.ValidationError``.
"""
from __future__ import annotations

import json
import math
from functools import lru_cache
from importlib import resources

KINDS = ("nominal", "lincov", "montecarlo", "compare", "budget", "size", "sweep", "nominal_open_loop")
_ALL = ("common",) + KINDS
#: keys whose value is an [x, y, z, rss] array of 3σ values
_QUADS = {"position_m", "velocity_mps", "attitude_deg", "angular_velocity_dps"}


@lru_cache(maxsize=None)
def _text(kind: str) -> str:
    if kind not in _ALL:
        raise ValueError(f"unknown schema '{kind}' (known: {', '.join(_ALL)})")
    return (resources.files("symascent.io") / "schemas" / f"{kind}.json").read_text(encoding="utf-8")


def load_schema(kind: str) -> dict:
    """The JSON Schema (a fresh dict) of ``symascent KIND --json``."""
    return json.loads(_text(kind))


@lru_cache(maxsize=None)
def _validator(kind: str):
    import jsonschema
    from referencing import Registry, Resource

    registry = Registry().with_resources(
        (s["$id"], Resource.from_contents(s)) for s in (load_schema(k) for k in _ALL))
    schema = load_schema(kind)
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema, registry=registry)


def _semantic_errors(obj, path=()):
    """Non-finite numbers and inconsistent rss entries (not expressible in JSON Schema).  Percent differences
    have the [x, y, z, rss] shape too but their rss entry is the difference of the rss values: not checked."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _semantic_errors(v, path + (k,))
            if (k in _QUADS and "percent_diff" not in path and isinstance(v, list) and len(v) == 4
                    and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
                rss = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
                if math.isfinite(rss) and abs(v[3] - rss) > 1e-6 * max(1.0, abs(rss)):
                    yield path + (k,), f"rss {v[3]!r} is not the root-sum-square of {v[:3]!r} ({rss!r})"
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _semantic_errors(v, path + (i,))
    elif isinstance(obj, float) and not math.isfinite(obj):
        yield path, f"{obj!r} is not a finite number"


def validate(kind: str, obj) -> None:
    """Raise ``jsonschema.ValidationError`` if ``obj`` breaks the ``--json`` contract of ``kind``."""
    import jsonschema

    v = _validator(kind)
    err = jsonschema.exceptions.best_match(v.iter_errors(obj))
    if err is not None:
        raise err
    for path, msg in _semantic_errors(obj):
        raise jsonschema.ValidationError(f"$.{'.'.join(map(str, path))}: {msg}", path=path)
