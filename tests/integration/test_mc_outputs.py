"""Monte Carlo outputs (issue 14 items 6, 8): batches stored compressed with what resume and the figures
need, removed after a complete run unless --keep-batches; resume bit-identical including the histories;
σ histories at every step where LinCov's transients are; the montecarlo command writes its figures."""
import numpy as np

from symascent import montecarlo
from symascent.cli.main import main
from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import ClosedLoop
from symascent.config import scenario as config
from symascent.montecarlo.batch import HIST_COLS, HIST_FULL_UNTIL_S, history_times

SC = config.load("baseline")


def test_batches_are_compressed_small_and_resume_bit_identical_with_histories(tmp_path):
    full = montecarlo.run(SC, 4, 9, batch=2, out=tmp_path / "a")
    files = sorted((tmp_path / "a" / "mc_batches").glob("batch_*.npz"))
    assert len(files) == 2
    per_sample = sum(f.stat().st_size for f in files) / 4
    assert per_sample < 160e3, per_sample              # was ~405 kB (all 152 components, uncompressed)
    assert full["z_hist"].shape[2] == len(HIST_COLS)
    files[1].unlink()                                   # an interrupted run
    resumed = montecarlo.run(SC, 4, 9, batch=2, out=tmp_path / "a", resume=True)
    for k in full:
        np.testing.assert_array_equal(full[k], resumed[k], err_msg=k)


def test_cli_removes_batches_unless_keep_batches_and_writes_figures(tmp_path, capsys):
    assert main(["montecarlo", "-n", "3", "--batch", "3", "--quiet", "--out", str(tmp_path / "a")]) == 0
    assert not (tmp_path / "a" / "mc_batches").exists()
    figs = sorted(p.name for p in (tmp_path / "a" / "figures").glob("*.png"))
    for name in ("mc_angular_velocity_dispersion_zoom.png", "mc_position_nav.png", "mc_outputs.png",
                 "mc_altitude_hair.png"):
        assert name in figs, figs
    assert main(["montecarlo", "-n", "3", "--batch", "3", "--quiet", "--no-plots", "--keep-batches",
                 "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "b" / "mc_batches" / "batch_00000.npz").exists()


def test_sigma_histories_at_every_step_through_the_body_rate_transient():
    cl = ClosedLoop(SC)
    fl = simulate.nominal(cl)
    th = history_times(fl.t_end, fl.t_fc, SC.sim.dt_s)
    early = th[th < HIST_FULL_UNTIL_S]
    np.testing.assert_allclose(np.diff(early), SC.sim.dt_s, atol=1e-9)        # LinCov's resolution
    assert th[-1] == fl.t_end and np.all(np.diff(th) > 0)
    data = montecarlo.run(SC, 4, 2, batch=4)
    ov = montecarlo.sigma_histories(fl, data, cl)
    w = ov["sigma_disp"]["omega_b"]
    assert len(ov["t"]) == len(w) == data["z_hist"].shape[1]
    j = np.argmax(np.linalg.norm(w[ov["t"] < 1.0], axis=1))
    assert 0.0 < ov["t"][j] < 1.0                        # the 0–1 s peak is resolved, not decimated away
    assert np.isfinite(ov["sigma_out"][-1]).all()
