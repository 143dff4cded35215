"""CLI handlers of issue 15: ``symascent verify`` and ``symascent report``, and the ``--until-ci``
options of ``montecarlo`` / ``compare`` (their loop is :func:`symascent.verify.run_until_ci`)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from symascent.cli.argtypes import nonnegative_int, positive_float, positive_int
from symascent.montecarlo.runner import DEFAULT_BATCH


def add_until_ci_arguments(q) -> None:
    q.add_argument("--until-ci", type=positive_float, default=None, metavar="REL",
                   help="add --batch samples after the first -n until every reported 3σ's 95 %% bootstrap "
                        "half-width is within REL of its value (or --max-n)")
    q.add_argument("--max-n", type=positive_int, default=20000, metavar="N", help="sample cap of --until-ci")


def add_verify_arguments(q) -> None:
    q.add_argument("--requirements", required=True, metavar="FILE",
                   help="TOML file of requirements (the sizing file; optional probability / confidence each)")
    q.add_argument("-n", "--samples", type=positive_int, default=None,
                   help="initial samples (default: the largest zero-failure sample size of the requirements)")
    q.add_argument("--seed", type=nonnegative_int, default=1,
                   help="root seed (sample i uses SeedSequence(seed) spawn i)")
    q.add_argument("--batch", type=positive_int, default=DEFAULT_BATCH, help="samples stepped together per kernel call")
    q.add_argument("--workers", type=positive_int, default=1, help="local worker processes")
    q.add_argument("--no-extend", dest="extend", action="store_false",
                   help="do not run more samples when N is too small for a verdict")
    q.add_argument("--max-n", type=positive_int, default=20000, metavar="N", help="sample cap when extending")
    q.add_argument("--sized", action="store_true",
                   help="verify at the grades 'symascent size' chooses for these requirements (else the case as given)")
    q.epilog = (q.epilog or "") + "\n" + EXIT_HELP


#: exit status of ``symascent verify`` by overall verdict (2 stays bad input, as for every command)
EXIT_STATUS = {"pass": 0, "fail": 1, "not-enough-samples": 3}
EXIT_HELP = """
exit status:
  0  every requirement passes
  1  at least one requirement fails (or, as for every command, the nominal flight
     fails physically: then stderr says 'symascent: failed: ...')
  2  bad input (one line on stderr naming the key or option)
  3  no requirement fails, but at least one has not enough samples for a verdict
     (run more: a larger -n or --max-n, or drop --no-extend)"""


def exit_status(out: dict) -> int:
    """0 pass, 1 fail, 3 not-enough-samples (the overall verdict: fail wins over undecided)."""
    return EXIT_STATUS[out["verdict"]]


HEAD = ("requirement", "limit", "p/c", "N", "fail", "N0", "verdict", "LC 3σ", "LC P(meet)", "margin σ")


def table_rows(out: dict) -> list[tuple]:
    return [(r["name"], f"{r['limit']:.5g}", f"{r['probability']:g}/{r['confidence']:g}", str(r["n_samples"]),
             str(r["n_failures"]), str(r["n_zero_failure"]), r["verdict"], f"{r['lincov_3sigma']:.5g}",
             f"{r['lincov_probability']:.6f}", f"{r['margin_sigma']:+.3f}") for r in out["requirements"]]


def text_table(out: dict) -> str:
    rows = [HEAD] + table_rows(out)
    w = [max(len(r[j]) for r in rows) for j in range(len(HEAD))]
    return "\n".join("  " + "  ".join(c.ljust(w[j]) if j in (0, 2, 6) else c.rjust(w[j]) for j, c in enumerate(r))
                     for r in rows)


def markdown(out: dict) -> str:
    md = [f"# Requirement verification: case {out['case']}", "",
          (f"N = {out['n_samples']} samples (initial {out['n_initial']}, rounds {out['n_rounds']}), "
           f"seed {out['seed']}, {out['n_failed_runs']} runs not reaching MECO; overall verdict "
           f"**{out['verdict']}**."), "",
          "| " + " | ".join(HEAD) + " |", "|" + "---|" * len(HEAD)]
    md += ["| " + " | ".join(r) + " |" for r in table_rows(out)]
    md += ["", "Definitions:", ""] + [f"- **{k}**: {v}" for k, v in out["definitions"].items()]
    return "\n".join(md) + "\n"


def cmd_verify(args, sc) -> dict:
    """``symascent verify --requirements FILE [-n N] [--no-extend] [--max-n N] [--sized] [--json] [--out DIR]``."""
    from symascent.analysis import verify
    from symascent.design.catalogue import load_catalogue
    from symascent.design.requirements import load_requirements
    from symascent.design.sizing_result import size
    from symascent.design.verification import sized_scenario
    quiet = args.quiet or args.json
    say = (lambda *a: None) if quiet else print
    reqs = load_requirements(args.requirements)
    verify.specs(reqs)                               # bad names / probabilities: exit 2 before any work
    if reqs.design:
        sc = sc.replace(**reqs.design)
    grades = None
    if args.sized:
        cat = load_catalogue(reqs.catalogue)
        sc, _, _, sol = size(sc, reqs, cat)
        grades = sol.grades
        sc = sized_scenario(sc, cat, grades)
        say("sized grades: " + ", ".join(f"{k} {v:.4g}" for k, v in grades.items()))
    out = verify.verify(sc, reqs, args.samples, args.seed, args.batch, args.workers, args.extend, args.max_n, say)
    out["requirements_file"] = str(args.requirements)
    out["grades"] = grades
    say(f"case {out['case']}: N = {out['n_samples']} samples (rounds {out['n_rounds']}), verdict {out['verdict']}; "
        f"LinCov {out['wall_s']['lincov']:.1f} s, MC {out['wall_s']['montecarlo']:.1f} s")
    say(text_table(out))
    if args.out and not args.no_plots:
        say(f"figure: {verify.exceedance_figure(out, Path(args.out) / 'figures' / 'verify_exceedance.png')}")
    out = {k: v for k, v in out.items() if not k.startswith("_")}
    if args.out:
        d = Path(args.out)
        d.mkdir(parents=True, exist_ok=True)
        from symascent.io import results
        meta = results.metadata(sc, "verify", summary=out, seed=args.seed, wall_s=sum(out["wall_s"].values()))
        (d / "verify.json").write_text(json.dumps(meta, indent=1))
        (d / "verify.md").write_text(markdown(out))
        say(f"results: {d / 'verify.json'} {d / 'verify.md'}")
    return out


def report_parser():
    from symascent.cli.main import ArgParser
    p = ArgParser(prog="symascent report", description="one self-contained HTML report of one or more output folders")
    p.add_argument("dirs", nargs="+", metavar="DIR", help="output folders written with --out")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="HTML file to write (default: DIR/report.html for one folder, ./report.html for several)")
    return p


def cmd_report(argv: list[str]) -> int:
    """``symascent report DIR [DIR …] [--out FILE]``."""
    from symascent.io import report
    args = report_parser().parse_args(argv)
    for d in args.dirs:
        if not Path(d).is_dir():
            print(f"symascent: error: report: '{d}' is not a directory", file=sys.stderr)
            return 2
    if len(args.dirs) == 1 and args.out is None:
        path = report.write_report(args.dirs[0])
    else:
        path = report.write_comparison(args.dirs, args.out or "report.html")
    print(path)
    return 0
