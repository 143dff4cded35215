"""DAVE-ML reader on the NESC model files, CasADi evaluation and clear errors."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from symascent.truth.earth import dml, nesc

MODELS = nesc.NESC_DIR / "models"


def _load(name, method="linear"):
    return dml.load(str(MODELS / f"{name}.dml"), method)


def test_all_nesc_models_load():
    for f in sorted(MODELS.glob("*.dml")):
        m = dml.load(str(f))
        assert m.outputs


def test_twostage_aero_tables():
    m = _load("twostage_aero")
    c = m.evaluate({"alpha": 3.0, "beta": 0.0})
    assert c["totalCoefficientOfLift"] == pytest.approx(0.5 * (0.24 + 0.49))
    assert c["totalCoefficientOfDrag"] == pytest.approx(0.5 * (0.23 + 0.25))   # α_T = 3
    assert c["aeroBodyMomentCoefficient_Pitch"] == pytest.approx(-0.09)
    assert c["sref"] == 7.0
    # extrapolate="neither": held at the end points
    assert m.evaluate({"alpha": 25.0, "beta": 0.0})["totalCoefficientOfLift"] == pytest.approx(1.6)
    # bspline passes through the table points
    b = _load("twostage_aero", "bspline")
    assert b.evaluate({"alpha": 4.0, "beta": 0.0})["totalCoefficientOfLift"] == pytest.approx(0.49)


def test_twostage_inertia_and_staging():
    m = _load("twostage_inertia")
    full = m.evaluate({"stagedFlag": 0.0, "stg1fuelUsed": 0.0, "stg2fuelUsed": 0.0})
    assert full["XMASS"] == pytest.approx(314000.0) and full["DXCG"] == pytest.approx(0.0)
    burnt = m.evaluate({"stagedFlag": 0.0, "stg1fuelUsed": 180000.0, "stg2fuelUsed": 0.0})
    assert burnt["XMASS"] == pytest.approx(134000.0)
    assert burnt["DXCG"] == pytest.approx(16.91879 - 9.421642)     # c.m. ahead of the MRC
    s2 = m.evaluate({"stagedFlag": 1.0, "stg1fuelUsed": 180000.0, "stg2fuelUsed": 0.0})
    assert s2["XMASS"] == pytest.approx(99000.0) and s2["vrsPositionOfMrc_X"] == pytest.approx(4.79798)
    assert s2["XIZZ"] == pytest.approx(941063.762626)


def test_twostage_prop():
    m = _load("twostage_prop")
    s1 = m.evaluate({"stg1firing": 1.0, "stg2firing": 0.0})
    assert s1["thrust"] == 17e6 and s1["mdot"] == pytest.approx(17e6 / (360 * 9.8066))
    off = m.evaluate({"stg1firing": 0.0, "stg2firing": 0.0})
    assert off["thrust"] == 0.0 and off["mdot"] == 0.0


def test_casadi_evaluation_matches_numeric():
    m = _load("twostage_inertia")
    f, u = ca.SX.sym("f"), ca.SX.sym("u")
    out = m.evaluate({"stagedFlag": f, "stg1fuelUsed": u, "stg2fuelUsed": 0.0 * u})
    F = ca.Function("F", [f, u], [out["XMASS"], out["XIYY"]])
    for flag, used in ((0.0, 5e4), (1.0, 0.0)):
        num = m.evaluate({"stagedFlag": flag, "stg1fuelUsed": used, "stg2fuelUsed": 0.0})
        assert np.allclose([float(v) for v in F(flag, used)], [num["XMASS"], num["XIYY"]])


def test_cannonball_sphere():
    s = nesc.sphere_from_dml()
    assert s.cd == 0.1 and s.mass_kg == pytest.approx(14.5939029)
    assert s.s_ref_m2 == pytest.approx(0.1963495 * 0.3048 ** 2)


_HEAD = '<DAVEfunc xmlns="http://daveml.org/2010/DAVEML"><fileHeader name="t"/>'


def test_unsupported_elements_are_named(tmp_path):
    p = tmp_path / "bad.dml"
    p.write_text(_HEAD + '<variableDef name="x" varID="x" units="nd"><calculation>'
                 '<math xmlns="http://www.w3.org/1998/Math/MathML"><apply><arcsinh/><cn>1</cn>'
                 '</apply></math></calculation><isOutput/></variableDef></DAVEfunc>')
    m = dml.load(str(p))
    with pytest.raises(dml.DmlError, match="arcsinh"):
        m.evaluate({})
    p.write_text(_HEAD + '<foo/></DAVEfunc>')
    with pytest.raises(dml.DmlError, match="foo"):
        dml.load(str(p))
    p.write_text(_HEAD + '<variableDef name="y" varID="y" units="nd"><isInput/></variableDef>'
                 '<variableDef name="z" varID="z" units="nd"><calculation><math xmlns='
                 '"http://www.w3.org/1998/Math/MathML"><ci>y</ci></math></calculation><isOutput/>'
                 '</variableDef></DAVEfunc>')
    with pytest.raises(dml.DmlError, match="input 'y'"):
        dml.load(str(p)).evaluate({})
