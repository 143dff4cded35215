"""Monte Carlo and compare through the CLI: --json contracts (package schemas), --rerun reproduces a
sample, bad -n exits 2, and a local Dask cluster gives the serial numbers."""
import json
import subprocess
import sys

import numpy as np
import pytest

from symascent import montecarlo
from symascent.cli.main import main
from symascent.config import scenario as config
from symascent.io import schemas

SC = config.load("baseline")


def same(a, b):
    for k in ("ok", "t_fc", "t_meco", "z_key", "sources"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_rerun_reproduces_one_sample_and_cli_json(tmp_path, capsys):
    assert main(["montecarlo", "-n", "4", "--batch", "2", "--seed", "3", "--json", "--out", str(tmp_path)]) == 0
    d = json.loads(capsys.readouterr().out)
    schemas.validate("montecarlo", d)
    assert d["n_samples"] == 4 and d["seed"] == 3 and d["n_failed"] == 0
    with np.load(tmp_path / "montecarlo.npz") as z:
        t_meco_2 = z["t_meco"][2]
    assert main(["montecarlo", "--seed", "3", "--rerun", "2", "--json"]) == 0
    one = json.loads(capsys.readouterr().out)
    assert one["burn_time_s"] == t_meco_2


def test_compare_cli_json(tmp_path, capsys):
    assert main(["compare", "-n", "8", "--batch", "8", "--json", "--out", str(tmp_path), "--no-plots"]) == 0
    d = json.loads(capsys.readouterr().out)
    schemas.validate("compare", d)
    assert d["montecarlo"]["n_samples"] == 8
    assert d["max_percent_diff"] >= 0 and d["worst_entry"]
    assert (tmp_path / "compare_baseline.md").exists() and (tmp_path / "compare_baseline.csv").exists()


@pytest.mark.parametrize("n", ["0", "-3", "many"])
def test_bad_samples_argument_exits_2(n, repo_root):
    r = subprocess.run([sys.executable, "-m", "symascent", "montecarlo", "-n", n], capture_output=True, text=True,
                       cwd=repo_root)
    # was `rc == 2 and "-n" in err or "samples" in err`, which passed for any exit code
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and ("-n" in lines[0] or "samples" in lines[0]) and n in lines[0], r.stderr


def test_local_dask_cluster_gives_the_serial_numbers():
    pytest.importorskip("dask.distributed", reason="Dask is the optional 'distributed' extra")
    a = montecarlo.run(SC, 4, 8, batch=2)
    b = montecarlo.run(SC, 4, 8, batch=2, scheduler="local", workers=2)
    same(a, b)
