"""Self-describing results: numeric arrays in ``.npz`` (no pickles) + JSON metadata."""
from __future__ import annotations

import datetime as _dt
import json
import subprocess
from pathlib import Path

import numpy as np

from symascent import __version__


def git_hash() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True,
                             text=True, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def metadata(scenario, kind: str, **extra) -> dict:
    return {"kind": kind, "symascent_version": __version__, "git": git_hash(),
            "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "scenario": scenario.to_dict(), **extra}


def save(outdir: str | Path, stem: str, arrays: dict, meta: dict) -> tuple[Path, Path]:
    """Write ``stem.npz`` (float/int arrays only) and ``stem.json``; returns both paths."""
    d = Path(outdir)
    d.mkdir(parents=True, exist_ok=True)
    clean = {k: np.asarray(v) for k, v in arrays.items()}
    for k, v in clean.items():
        if v.dtype == object:
            raise TypeError(f"results: array '{k}' has object dtype (no pickles allowed)")
    npz = d / f"{stem}.npz"
    np.savez_compressed(npz, **clean)
    js = d / f"{stem}.json"
    js.write_text(json.dumps({**meta, "arrays": {k: list(v.shape) for k, v in clean.items()}}, indent=1))
    return npz, js


def load(outdir: str | Path, stem: str) -> tuple[dict, dict]:
    d = Path(outdir)
    with np.load(d / f"{stem}.npz", allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    return arrays, json.loads((d / f"{stem}.json").read_text())
