"""AD gradient of an insertion 3σ with respect to the ACS natural frequency vs central finite
differences of the numeric LinCov (issue acceptance: 1e-4 relative).  Heavy (~5 min): run with -m slow."""
import pytest


@pytest.mark.slow
def test_ad_gradient_matches_finite_differences():
    import importlib.util
    from pathlib import Path
    spec = importlib.util.spec_from_file_location(
        "dg", Path(__file__).resolve().parents[2] / "studies" / "design_gradient" / "run.py")
    dg = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(dg)
    from symascent.closedloop.assembly import ClosedLoop
    from symascent.config import scenario as config
    from symascent.design.mx_oracle import INSERTION, DesignLinCov
    cl = ClosedLoop(config.load("baseline"))
    d0 = cl.design0()
    y, J = DesignLinCov(cl).evaluate(d0)
    fd = dg.fd_column(d0, 0, 1e-2)
    k = INSERTION.index("fpa_deg")
    assert J[k, 0] == pytest.approx(fd[k], rel=1e-4)
