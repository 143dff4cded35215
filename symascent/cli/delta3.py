"""``symascent optimize-nominal --case delta3_gto``: the Delta III benchmark from the command line.

The lead wires :func:`cmd_optimize_delta3` into ``symascent/cli.py``; it takes the parsed
arguments (``out``, ``json``, ``quiet``, ``no_plots``, ``sets`` are used when present) and the case
(``"delta3_gto"``, a TOML path, or None for the built-in file), prints the summary and returns the
JSON-able dict.  Non-convergence raises :class:`symascent.design.multiphase.OptimizationFailed`
(a ``RuntimeError``), bad input :class:`symascent.config.ConfigError`.
"""
from __future__ import annotations

import json
from pathlib import Path

from symascent.config import ConfigError, parse_value
from symascent.design import delta3 as d3


def _case_path(sc_or_path):
    if sc_or_path is None or str(sc_or_path) == "delta3_gto":
        return d3.DEFAULT_CASE
    p = Path(str(sc_or_path))
    if p.suffix == ".toml" and p.exists():
        return p
    raise ConfigError(f"case: '{sc_or_path}' is neither 'delta3_gto' nor an existing .toml file")


def parse_overrides(sets) -> dict:
    out = {}
    for s in sets or []:
        if "=" not in s:
            raise ConfigError(f"--set: expected KEY=VALUE, got '{s}'")
        k, v = s.split("=", 1)
        out[k.strip()] = parse_value(v.strip())
    return out


def report_lines(s: dict) -> list[str]:
    """The human-readable summary of :func:`symascent.design.delta3.optimize_delta3`."""
    fm = s["final_mesh_from_guess"]
    out = [f"Delta III to GTO (Betts 2010, Ex. 6.15), mass flow {s['mass_flow']}",
           (f"  delivered mass   {s['final_mass_kg']:.4f} kg   (Betts {s['betts_final_mass_kg']:.3f} kg, "
            f"ASSET {s['asset_final_mass_kg']:.3f} kg; ours − Betts {s['difference_kg']:+.4f} kg = "
            f"{s['difference_pct']:+.2e} %)")]
    for ph in s["phases"]:
        out.append(f"  phase {ph['name']:24s} {ph['start_s']:9.3f} – {ph['end_s']:9.3f} s")
    out.append(f"  Ipopt {s['ipopt_status']}, {s['iterations']} iterations on the final mesh "
               f"{s['intervals']} (Radau degree {s['degree']}, {s['nlp_variables']} variables)")
    out.append(f"  final mesh from the honest guess: {fm['iterations']} iterations, solve "
               f"{fm['solve_s']:.2f} s (NLP build {fm['build_s']:.2f} s); whole refinement {s['total_s']:.2f} s")
    out.append("  refinement history:")
    for h in s["refinement"]:
        moved = "" if h["moved_kg"] is None else f", moved {h['moved_kg']:.2e} kg"
        out.append(f"    {h['round']}: intervals {h['intervals']} mass {h['final_mass_kg']:.6f} kg{moved}, "
                   f"max interval error {h['max_error']:.2e}, {h['iterations']} iter, {h['solve_s']:.2f} s")
    rs = s["resim"]
    out.append(f"  re-simulation (DOP853): final mass {rs['final_mass_kg']:.4f} kg; element errors "
               + ", ".join(f"{k} {v:+.3g}" for k, v in rs["errors"].items())
               + ("  (all within tolerance)" if all(rs["within_tolerance"].values()) else "  (OUT OF TOLERANCE)"))
    return out


def cmd_optimize_delta3(args, sc_or_path) -> dict:
    """Solve, re-simulate, print the summary, write ``delta3.json`` and figures to ``--out``."""
    case = d3.load_case(_case_path(sc_or_path), parse_overrides(getattr(args, "sets", None)))
    quiet = getattr(args, "quiet", False) or getattr(args, "json", False)
    say = (lambda msg: None) if quiet else print
    res = d3.optimize_delta3(case, say=say)
    s = res.summary
    for line in report_lines(s):
        say(line)
    out = getattr(args, "out", None)
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "delta3.json").write_text(json.dumps(s, indent=1))
        if not getattr(args, "no_plots", False):
            from symascent.plotting.delta3 import figures
            paths = figures(res, Path(out) / "figures")
            say(f"  figures: {', '.join(str(p) for p in paths)}")
    return s
