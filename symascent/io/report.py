"""One self-contained HTML run report (issue 15).

``write_report(DIR)`` writes ``DIR/report.html`` from what a run left in its output folder: the JSON
metadata of :func:`symascent.results.save` (``kind``, version, git hash, creation time, the scenario as
run, seed, summary, timings, warnings), other JSON summaries (``sizing.json``, ``verify.json``,
bootstrap tables), the Markdown tables (``*.md``) and every ``figures/*.png``, embedded as base64
data URIs.  The file needs nothing else to open (no scripts or styles fetched, no Python).
``write_comparison([DIR, …], FILE)`` puts several runs side by side.

A small inline script marks, on load, how many images decoded (``body[data-images-ok="k/M"]``) and
counts script errors (``body[data-errors]``): the headless-browser test reads both from the DOM.
"""
from __future__ import annotations

import base64
import datetime as _dt
import html
import json
import math
from pathlib import Path

from symascent import __version__

STYLE = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:1.5em;color:#222;max-width:100%}
h1{font-size:1.5em;margin-bottom:.2em} h2{font-size:1.2em;border-bottom:1px solid #ccc;margin-top:1.4em}
h3{font-size:1.05em} table{border-collapse:collapse;margin:.5em 0;font-size:.85em}
td,th{border:1px solid #ccc;padding:2px 6px;text-align:right;vertical-align:top} th{background:#f0f0f0}
td:first-child,th:first-child{text-align:left} .warn{background:#fff4ce;border:1px solid #e0b000;padding:.4em .8em}
.ok{background:#e6f4e6;border:1px solid #6a6;padding:.4em .8em} figure{display:inline-block;margin:.4em;
max-width:48%;vertical-align:top} figure img{max-width:100%;border:1px solid #ddd} figcaption{font-size:.8em}
.runs{display:grid;grid-auto-flow:column;grid-auto-columns:minmax(0,1fr);gap:1.5em} .runs figure{max-width:100%}
.tw{overflow-x:auto;max-width:100%} b.more{white-space:nowrap} code,pre{font-size:.8em}
details{margin:.5em 0} .pass{color:#070}.fail{color:#b00}.more{color:#a60}
"""

SCRIPT = """
window.__errors = 0;
window.addEventListener('error', function(){ window.__errors += 1; document.body.dataset.errors = window.__errors; });
window.addEventListener('load', function(){
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) { if (imgs[i].complete && imgs[i].naturalWidth > 0) ok++; }
  document.body.dataset.imagesOk = ok + '/' + imgs.length;
  document.body.dataset.errors = window.__errors;
});
"""


def esc(x) -> str:
    return html.escape(str(x))


def fmt(v) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return esc(v)
    if isinstance(v, float):
        return esc(f"{v:.6g}") if math.isfinite(v) else esc(v)
    if isinstance(v, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v) and len(v) <= 6:
        return ", ".join(fmt(x) for x in v)
    if isinstance(v, (dict, list)):
        return f"<code>{esc(json.dumps(v)[:300])}</code>"
    return esc(v)


def table(head: list, rows: list) -> str:
    h = "".join(f"<th>{esc(c)}</th>" for c in head)
    body = "".join("<tr>" + "".join(f"<td>{c if isinstance(c, _Raw) else fmt(c)}</td>" for c in r) + "</tr>"
                   for r in rows)
    return f'<div class="tw"><table><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table></div>'


class _Raw(str):
    """Cell content that is already HTML."""


def flatten(d, prefix: str = "") -> dict:
    out = {}
    for k, v in (d or {}).items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


# ------------------------------------------------------------------------------------------------
# reading an output folder

def load_run(d: str | Path) -> dict:
    """Everything the report shows, read from folder d (unreadable files become warnings)."""
    d = Path(d)
    run = {"dir": str(d), "meta": {}, "other": {}, "markdown": {}, "figures": [], "warnings": []}
    for f in sorted(d.glob("*.json")):
        try:
            obj = json.loads(f.read_text())
        except (OSError, ValueError) as exc:
            run["warnings"].append(f"{f.name}: unreadable ({exc})")
            continue
        if isinstance(obj, dict) and "kind" in obj and "scenario" in obj:
            run["meta"][f.stem] = obj
        else:
            run["other"][f.stem] = obj
    for f in sorted(d.glob("*.md")):
        run["markdown"][f.name] = f.read_text(errors="replace")
    for f in sorted((d / "figures").glob("*.png")):
        run["figures"].append((f.name, base64.b64encode(f.read_bytes()).decode("ascii")))
    run["warnings"] += derived_warnings(run)
    return run


def derived_warnings(run: dict) -> list[str]:
    w = []
    for stem, m in run["meta"].items():
        w += [f"{stem}: {x}" for x in m.get("warnings", []) or []]
        s = m.get("summary") or {}
        if m.get("failed"):
            w.append(f"{stem}: {len(m['failed'])} sample(s) failed, e.g. index {m['failed'][0].get('index')}: "
                     f"{m['failed'][0].get('reason')}")
        u = s.get("until_ci")
        if u and not u.get("met"):
            w.append(f"{stem}: --until-ci {u.get('rel')} not met at the cap N = {u.get('n_reached')} "
                     f"(worst {u.get('worst_entry')}: {u.get('worst_rel_half_width'):.4g})")
        if s.get("verdict") and s.get("verdict") != "pass":
            w.append(f"{stem}: verdict {s['verdict']}")
    sz = run["other"].get("sizing")
    if isinstance(sz, dict):
        v = sz.get("verification") or {}
        if v.get("lincov_all_met") is False:
            w.append("sizing: LinCov at the chosen grades does not meet every requirement")
    if not run["meta"] and not run["other"]:
        w.append("no JSON results found in this folder")
    return w


def scenario_of(run: dict) -> dict:
    for m in run["meta"].values():
        return m.get("scenario") or {}
    return {}


def case_of(run: dict) -> str:
    return str(scenario_of(run).get("meta", {}).get("name", Path(run["dir"]).name))


# ------------------------------------------------------------------------------------------------
# sections

def section_meta(run: dict) -> str:
    if not run["meta"]:
        from symascent.io.results import git_hash
        return (f"<h2>Runs</h2><p>no results metadata in this folder (no JSON written by results.save); the "
                f"report writer is symascent {esc(__version__)} at git {esc(git_hash())}</p>")
    rows = []
    for stem, m in run["meta"].items():
        s = m.get("summary") or {}
        wall = m.get("wall_s", s.get("wall_s"))
        if isinstance(wall, dict):
            wall = sum(v for v in wall.values() if isinstance(v, (int, float)))
        rows.append([stem, m.get("kind"), m.get("symascent_version"), m.get("git"), m.get("created_utc"),
                     m.get("seed", s.get("seed")), s.get("n_samples"), wall])
    out = "<h2>Runs</h2>" + table(["file", "kind", "version", "git", "created (UTC)", "seed", "N", "wall s"], rows)
    timing = [[f"{stem}: {k}", v] for stem, m in run["meta"].items() for k, v in flatten(m.get("timing")).items()]
    if timing:
        out += "<h3>Timings, s</h3>" + table(["step", "s"], timing)
    return out


def section_warnings(run: dict) -> str:
    if not run["warnings"]:
        return '<h2>Warnings</h2><p class="ok">none</p>'
    return "<h2>Warnings</h2>" + "".join(f'<p class="warn">{esc(w)}</p>' for w in run["warnings"])


def summary_tables(s: dict) -> str:
    out = ""
    ins = s.get("insertion_3sigma")
    if isinstance(ins, dict):
        out += "<h3>Insertion 3σ</h3>" + table(["quantity", "3σ"], list(ins.items()))
    kps = s.get("key_points")
    if isinstance(kps, dict):
        rows = []
        for kp, v in kps.items():
            for grp in ("dispersion_3sigma", "nav_error_3sigma"):
                for q, x in (v.get(grp) or {}).items():
                    rows.append([kp, grp.split("_")[0], q] + (list(x) if isinstance(x, list) else ["", "", "", x]))
        out += "<h3>Key points (3σ: x, y, z, RSS)</h3>" + table(["key point", "", "quantity", "x", "y", "z", "RSS"],
                                                                 rows)
    reqs = s.get("requirements")
    if isinstance(reqs, list) and reqs and isinstance(reqs[0], dict):
        keys = [k for k in reqs[0] if not isinstance(reqs[0][k], (dict, list))]
        keys.sort(key=lambda k: {"name": 0, "verdict": 1}.get(k, 2))       # the verdict beside the name
        out += "<h3>Requirements</h3>" + table(keys, [[_verdict(r.get(k)) if k == "verdict" else r.get(k)
                                                       for k in keys] for r in reqs])
    rest = {k: v for k, v in flatten({k: v for k, v in s.items()
                                      if k not in ("insertion_3sigma", "key_points", "requirements", "nominal",
                                                   "definitions")}).items()}
    if rest:
        out += (f"<details{'' if out else ' open'}><summary>other summary values</summary>"
                + table(["key", "value"], list(rest.items())) + "</details>")
    return out


def _verdict(v):
    cls = {"pass": "pass", "fail": "fail"}.get(v, "more")
    return _Raw(f'<b class="{cls}">{esc(v)}</b>')


def section_results(run: dict) -> str:
    out = "<h2>Results</h2>"
    for stem, m in run["meta"].items():
        out += f"<h3>{esc(stem)} ({esc(m.get('kind'))})</h3>" + summary_tables(m.get("summary") or {})
    for stem, obj in run["other"].items():
        out += f"<h3>{esc(stem)}.json</h3>"
        out += summary_tables(obj) if isinstance(obj, dict) else f"<pre>{esc(json.dumps(obj)[:2000])}</pre>"
    for name, text in run["markdown"].items():
        out += f"<details open><summary>{esc(name)}</summary>{markdown_html(text)}</details>"
    return out


def markdown_html(text: str) -> str:
    """The Markdown subset the project writes: headings, pipe tables, bullet lists, paragraphs."""
    out, tab = [], []

    def flush():
        if tab:
            rows = [[c.strip() for c in r.strip().strip("|").split("|")] for r in tab
                    if not set(r.replace("|", "").strip()) <= set("-: ")]
            out.append(table(rows[0], rows[1:]) if rows else "")
            tab.clear()
    for line in text.splitlines():
        if line.strip().startswith("|"):
            tab.append(line)
            continue
        flush()
        if line.startswith("#"):
            lvl = min(len(line) - len(line.lstrip("#")) + 2, 6)
            out.append(f"<h{lvl}>{esc(line.lstrip('#').strip())}</h{lvl}>")
        elif line.startswith("- "):
            out.append(f"<li>{esc(line[2:]).replace('**', '')}</li>")
        elif line.strip():
            out.append(f"<p>{esc(line).replace('**', '')}</p>")
    flush()
    return "\n".join(out)


def section_figures(run: dict) -> str:
    if not run["figures"]:
        return "<h2>Figures</h2><p>none in figures/</p>"
    figs = "".join(f'<figure><img alt="{esc(n)}" src="data:image/png;base64,{b}"><figcaption>{esc(n)}'
                   f"</figcaption></figure>" for n, b in run["figures"])
    return f"<h2>Figures ({len(run['figures'])})</h2>{figs}"


def section_scenario(run: dict) -> str:
    sc = flatten(scenario_of(run))
    if not sc:
        return ""
    return (f"<h2>Scenario as run</h2><details><summary>{len(sc)} keys</summary>"
            + table(["key", "value"], list(sc.items())) + "</details>")


def run_html(run: dict) -> str:
    return "".join(f(run) for f in (section_meta, section_warnings, section_results, section_figures,
                                    section_scenario))


def page(title: str, body: str) -> str:
    stamp = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{esc(title)}</title>'
            f"<style>{STYLE}</style><script>{SCRIPT}</script></head><body>"
            f"<h1>{esc(title)}</h1><p>symascent {esc(__version__)} report, written {esc(stamp)}</p>"
            f"{body}</body></html>\n")


def write_report(outdir: str | Path) -> Path:
    """``outdir/report.html`` for the run in outdir."""
    d = Path(outdir)
    run = load_run(d)
    p = d / "report.html"
    p.write_text(page(f"symascent run report: {case_of(run)} ({', '.join(run['meta']) or d.name})", run_html(run)),
                 encoding="utf-8")
    return p


def write_comparison(dirs: list, path: str | Path) -> Path:
    """Several runs side by side: their key facts and insertion 3σ in one table, the scenario keys
    that differ, then each run's full report in its own column."""
    runs = [load_run(d) for d in dirs]
    names = [f"{case_of(r)} ({Path(r['dir']).name})" for r in runs]
    body = "<h2>Side by side</h2>" + table(["", *names], comparison_rows(runs))
    flat = [flatten(scenario_of(r)) for r in runs]
    keys = sorted(set().union(*flat))
    diff = [[k, *[f.get(k, "—") for f in flat]] for k in keys if len({json.dumps(f.get(k)) for f in flat}) > 1]
    body += "<h2>Scenario differences</h2>" + (table(["key", *names], diff) if diff else "<p>none</p>")
    body += '<div class="runs">' + "".join(f"<div><h2>{esc(n)}</h2>{run_html(r)}</div>"
                                           for n, r in zip(names, runs)) + "</div>"
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(page(f"symascent comparison of {len(runs)} runs", body), encoding="utf-8")
    return p


def comparison_rows(runs: list) -> list:
    def first(r, key):
        for m in r["meta"].values():
            v = m.get(key, (m.get("summary") or {}).get(key))
            if v is not None:
                return v
        return None
    rows = [[k, *[first(r, k) for r in runs]] for k in ("kind", "symascent_version", "git", "seed", "created_utc")]
    rows.append(["warnings", *[len(r["warnings"]) for r in runs]])
    ins = [next((m["summary"]["insertion_3sigma"] for m in r["meta"].values()
                 if isinstance((m.get("summary") or {}).get("insertion_3sigma"), dict)), {}) for r in runs]
    for k in sorted(set().union(*ins), key=lambda k: list(ins[0]).index(k) if k in ins[0] else 99):
        rows.append([f"insertion 3σ {k}", *[i.get(k, "—") for i in ins]])
    return rows
