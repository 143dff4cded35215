"""AD gradient of an insertion 3σ with respect to the ACS natural frequency vs central finite
differences of the numeric LinCov (issue acceptance: 1e-4 relative).  Heavy (~5 min): run with -m slow."""
import pytest


@pytest.mark.slow
def test_ad_gradient_matches_finite_differences():
    import importlib.util
    import sys
    from pathlib import Path
    study = Path(__file__).resolve().parents[2] / "studies" / "design_gradient"
    if str(study) not in sys.path:
        sys.path.insert(0, str(study))          # the study's own MX oracle (mx_oracle.py) and run.py
    spec = importlib.util.spec_from_file_location("dg", study / "run.py")
    dg = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(dg)
    from mx_oracle import INSERTION, DesignLinCov

    from symascent.closedloop.assembly import ClosedLoop
    from symascent.config import scenario as config
    cl = ClosedLoop(config.load("baseline"))
    d0 = cl.design0()
    y, J = DesignLinCov(cl).evaluate(d0)
    fd = dg.fd_column(d0, 0, 1e-2)
    k = INSERTION.index("fpa_deg")
    assert J[k, 0] == pytest.approx(fd[k], rel=1e-4)
