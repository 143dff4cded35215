"""symascent verify (requirement verdicts from MC samples, LinCov probability and margin, same-seed
extension, exit status 0 / 1 / 3 by verdict) and montecarlo --until-ci (stops at a precision; equals the
fixed-N run of the N reached).
Small N throughout: probability/confidence 0.8/0.8 need N₀ = 8 samples."""
import json
import math

import numpy as np
import pytest

from symascent import config, montecarlo
from symascent.analysis import order_statistics as vs
from symascent.analysis import verify
from symascent.cli.main import main
from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import ClosedLoop

SC = config.load("baseline")
P, C = 0.8, 0.8                      # N0 = ceil(ln 0.2 / ln 0.8) = 8


def reqfile(tmp_path, entries: dict, name="req.toml"):
    lines = ["[requirements]"]
    for k, L in entries.items():
        lines.append(f'"{k}" = {{limit = {L!r}, probability = {P}, confidence = {C}}}')
    f = tmp_path / name
    f.write_text("\n".join(lines) + "\n")
    return f


def run_cli(capsys, argv):
    capsys.readouterr()
    rc = main(argv)
    out = capsys.readouterr()
    return rc, out


def test_violated_requirement_fails_and_generous_ones_pass(tmp_path, capsys):
    f = reqfile(tmp_path, {"insertion_3sigma.altitude_m": 1e-6,                  # every sample violates it
                           "insertion_3sigma.speed_mps": 1e6,
                           "key_points.t_meco.nav_error_3sigma.position_m.rss": 1e9})
    rc, out = run_cli(capsys, ["verify", "--requirements", str(f), "--json", "--out", str(tmp_path / "v")])
    assert rc == 1, out.err                              # a requirement fails: exit status 1
    d = json.loads(out.out)
    r = {x["name"]: x for x in d["requirements"]}
    assert d["n_samples"] == vs.zero_failure_n(P, C) == 8 and not d["extended"]
    tiny, big, rss = (r[k] for k in ("insertion_3sigma.altitude_m", "insertion_3sigma.speed_mps",
                                     "key_points.t_meco.nav_error_3sigma.position_m.rss"))
    assert tiny["verdict"] == "fail" and tiny["n_failures"] == 8
    assert tiny["lincov_probability"] < 1e-6 and tiny["margin_sigma"] < -2.99
    assert big["verdict"] == rss["verdict"] == "pass" and big["n_failures"] == rss["n_failures"] == 0
    assert big["lincov_probability"] == pytest.approx(1.0) and rss["lincov_probability"] == pytest.approx(1.0)
    assert d["verdict"] == "fail" and not d["all_pass"]
    # margin definition: limit/σ − 3, σ the LinCov 1σ
    assert big["margin_sigma"] == pytest.approx(1e6 / big["lincov_sigma"] - 3)
    for name in ("verify.json", "verify.md", "report.html", "figures/verify_exceedance.png"):
        assert (tmp_path / "v" / name).exists()
    assert "| insertion_3sigma.altitude_m |" in (tmp_path / "v" / "verify.md").read_text()
    meta = json.loads((tmp_path / "v" / "verify.json").read_text())
    assert meta["kind"] == "verify" and meta["summary"]["verdict"] == "fail" and "_samples" not in meta["summary"]
    # the same samples against the generous requirements only: every one passes, exit status 0
    g = reqfile(tmp_path, {"insertion_3sigma.speed_mps": 1e6,
                           "key_points.t_meco.nav_error_3sigma.position_m.rss": 1e9}, name="generous.toml")
    rc, out = run_cli(capsys, ["verify", "--requirements", str(g), "--json"])
    assert rc == 0, out.err
    assert json.loads(out.out)["verdict"] == "pass"


def test_extension_uses_the_same_per_index_seeds(tmp_path, capsys):
    # a limit between the 3rd and 4th largest |altitude deviation| of the first 10 samples: the
    # verdict at 4 samples is undecided, so verify extends; the failures counted are those of a fixed run
    data = verify.run_range(SC, 1, 0, 10)
    cl = ClosedLoop(SC)
    fl = simulate.nominal(cl)
    st = montecarlo.statistics(cl, fl, data, 1)
    x = np.sort(np.abs(st.insertion_deviations[:, 1]))[::-1]
    L = float(0.5 * (x[0] + x[1]))                     # exactly one failure among the 10
    a = verify.run_range(SC, 1, 0, 4)
    b = verify.run_range(SC, 1, 4, 10, batch=3)
    np.testing.assert_array_equal(np.concatenate([a["z_key"], b["z_key"]]), data["z_key"])
    f = reqfile(tmp_path, {"insertion_3sigma.altitude_m": L})
    rc, out = run_cli(capsys, ["verify", "--requirements", str(f), "-n", "4", "--max-n", "10", "--json"])
    d = json.loads(out.out)
    assert rc == {"pass": 0, "fail": 1, "not-enough-samples": 3}[d["verdict"]], out.err
    r = d["requirements"][0]
    N = d["n_samples"]
    assert d["extended"] and d["n_rounds"][0] == 4 and N == d["n_rounds"][-1] and 8 <= N <= 10
    k = int(np.sum(np.abs(st.insertion_deviations[:N, 1]) > L))   # failures of the fixed run's first N samples
    assert r["n_failures"] == k and r["verdict"] == vs.verdict(N, k, P, C)
    assert r["verdict"] != "not-enough-samples" or N == 10
    rc, out = run_cli(capsys, ["verify", "--requirements", str(f), "-n", "4", "--no-extend", "--json"])
    d = json.loads(out.out)
    assert d["n_samples"] == 4 and d["requirements"][0]["verdict"] == "not-enough-samples"
    assert rc == 3 and d["verdict"] == "not-enough-samples"          # undecided: exit status 3, not 0


def test_exit_status_of_each_overall_verdict():
    """fail wins over undecided; the three statuses differ from each other and from bad input (2)."""
    from symascent.cli.verify import EXIT_STATUS, exit_status
    assert exit_status({"verdict": vs.PASS}) == 0
    assert exit_status({"verdict": vs.FAIL}) == 1
    assert exit_status({"verdict": vs.MORE}) == 3
    assert set(EXIT_STATUS) == {vs.PASS, vs.FAIL, vs.MORE} and len(set(EXIT_STATUS.values()) | {2}) == 4


def test_unsupported_or_bad_requirement_exits_2_naming_the_key(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text('[requirements]\n"key_points.t_meco.dispersion_3sigma.position_m" = 5.0\n')
    rc, out = run_cli(capsys, ["verify", "--requirements", str(f)])
    assert rc == 2 and "key_points.t_meco.dispersion_3sigma.position_m" in out.err
    assert len(out.err.strip().splitlines()) == 1
    f.write_text('[requirements]\n"insertion_3sigma.altitude_m" = {limit = 5.0, confidence = 0.2}\n')
    rc, out = run_cli(capsys, ["verify", "--requirements", str(f)])
    assert rc == 2 and "insertion_3sigma.altitude_m.confidence" in out.err
    f.write_text('[requirements]\n"insertion_3sigma.altitude_m" = {probability = 0.9}\n')
    rc, out = run_cli(capsys, ["verify", "--requirements", str(f)])
    assert rc == 2 and "insertion_3sigma.altitude_m.probability" in out.err


def test_gaussian_probabilities():
    assert verify.gchisq_cdf(9.0, [1.0]) == pytest.approx(math.erf(3 / math.sqrt(2)), abs=1e-12)
    assert 1 - verify.gchisq_cdf(36.0, [1.0, 0, 0]) == pytest.approx(math.erfc(3 * math.sqrt(2)), rel=1e-6)
    assert verify.gchisq_cdf(1e18, [1.0, 0.5, 0.1]) == 1.0 and verify.gchisq_cdf(0.0, [1.0, 1.0, 1.0]) == 0.0
    # isotropic 3-D: chi-square with 3 degrees of freedom
    from scipy.stats import chi2
    assert verify.gchisq_cdf(7.0, [2.0, 2.0, 2.0]) == pytest.approx(chi2.cdf(3.5, 3), abs=1e-8)
    lam = np.array([4.0, 1.0, 0.25])
    e = np.random.default_rng(0).standard_normal((400_000, 3)) * np.sqrt(lam)
    assert verify.gchisq_cdf(9.0, lam) == pytest.approx(np.mean(np.sum(e ** 2, 1) <= 9.0), abs=3e-3)


def test_until_ci_stops_at_the_precision_and_equals_the_fixed_n_run(capsys):
    cl = ClosedLoop(SC)
    fl = simulate.nominal(cl)
    st4 = montecarlo.statistics(cl, fl, verify.run_range(SC, 3, 0, 4), 3)
    _, _, r4 = verify.precise_enough(verify.half_widths(st4), 1.0)
    rel = 0.999 * r4                                    # not met at N = 4: at least one more batch
    argv = ["montecarlo", "-n", "4", "--batch", "2", "--seed", "3", "--until-ci", repr(rel), "--max-n", "8", "--json"]
    rc, out = run_cli(capsys, argv)
    assert rc == 0, out.err
    a = json.loads(out.out)
    u = a["until_ci"]
    N = u["n_reached"]
    assert N in (6, 8) and a["n_samples"] == N
    assert u["met"] == (u["worst_rel_half_width"] <= rel) and (u["met"] or N == 8)
    rc, out = run_cli(capsys, ["montecarlo", "-n", str(N), "--seed", "3", "--json"])
    b = json.loads(out.out)
    for k in ("wall_s", "samples_per_s", "until_ci"):
        a.pop(k, None), b.pop(k, None)
    assert a == b
    with pytest.raises(SystemExit) as e:
        main(["montecarlo", "--until-ci", "0"])
    assert e.value.code == 2


def test_requirements_reader_takes_optional_probability_and_confidence(tmp_path):
    from symascent.design.requirements import load_requirements
    f = tmp_path / "r.toml"
    f.write_text('[requirements]\n"insertion_3sigma.altitude_m" = 250.0\n'
                 '"insertion_3sigma.speed_mps" = {limit = 0.7, probability = 0.99}\n'
                 '[requirements.key_points.t_meco.nav_error_3sigma.position_m.rss]\nlimit = 600.0\nconfidence = 0.95\n')
    r = load_requirements(f)
    assert r.limits == {"insertion_3sigma.altitude_m": 250.0, "insertion_3sigma.speed_mps": 0.7,
                        "key_points.t_meco.nav_error_3sigma.position_m.rss": 600.0}
    sp = {s["name"]: s for s in verify.specs(r)}
    assert (sp["insertion_3sigma.altitude_m"]["probability"], sp["insertion_3sigma.altitude_m"]["confidence"]) == \
        (verify.DEFAULT_PROBABILITY, verify.DEFAULT_CONFIDENCE)
    assert sp["insertion_3sigma.speed_mps"]["probability"] == 0.99
    assert sp["insertion_3sigma.speed_mps"]["confidence"] == verify.DEFAULT_CONFIDENCE
    assert sp["key_points.t_meco.nav_error_3sigma.position_m.rss"]["confidence"] == 0.95
