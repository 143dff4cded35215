"""lincov writes its insertion table (Markdown and CSV with named columns) to --out; the budget bars
have distinct styles for every source group (issue 14 item 8)."""
import csv

from symascent.cli.main import main
from symascent.plotting.budget import distinct_styles


def test_lincov_writes_its_insertion_table(tmp_path, capsys):
    assert main(["lincov", "--quiet", "--no-plots", "--out", str(tmp_path)]) == 0
    with open(tmp_path / "lincov_insertion_baseline.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["quantity", "description", "unit", "lincov_3sigma", "seed_lincov_3sigma", "ratio_to_seed"]
    by = {r["quantity"]: r for r in rows}
    assert set(by) >= {"burn_time_s", "altitude_m", "speed_mps", "fpa_deg", "inclination_deg", "raan_deg"}
    assert by["altitude_m"]["unit"] == "m" and 0.9 < float(by["altitude_m"]["ratio_to_seed"]) < 1.1
    md = (tmp_path / "lincov_insertion_baseline.md").read_text()
    assert "| altitude_m | altitude | m |" in md


def test_budget_styles_are_distinct_for_23_groups():
    st = distinct_styles(23)
    assert len(set(st)) == 23
