"""Atmospheric 6-DOF step: initial conditions, invariants, CasADi step Function."""
from __future__ import annotations

import numpy as np
import pytest

from symascent.math import quaternion as qt
from symascent.truth.earth import geodesy, nesc, sixdof


def _case(cid):
    case = nesc.load_cases()[cid]
    env = nesc.environment(case)
    veh = nesc.sphere_from_dml(cd_override=case["cd_override"])
    return case, env, veh, nesc.initial_state(case, veh, env)


def test_initial_state_from_nesc_definition():
    _c, env, _veh, x0 = _case("09")
    lat, lon, alt, v_ned = geodesy.navigation_outputs(x0[0:3], x0[3:6], 0.0, env.earth)
    assert abs(lat) < 1e-15 and abs(lon) < 1e-15 and abs(alt) < 1e-8
    assert np.allclose(v_ned, np.array([0, 1000.0, -1000.0]) * 0.3048, atol=1e-9)
    # heading east: body x along local east = inertial +y at (0, 0)
    T_i2b = qt.qdcm(x0[6:10])
    assert np.allclose(T_i2b @ np.array([0, 1.0, 0]), [1, 0, 0], atol=1e-12)


def test_torque_free_sphere_keeps_its_rates_and_unit_quaternion():
    _c, env, veh, x0 = _case("04")
    _t, X = sixdof.simulate(env, veh, x0, 2.0, 0.01)
    assert np.allclose(X[:, 10:13], x0[10:13], rtol=0, atol=1e-14)
    assert np.allclose(np.linalg.norm(X[:, 6:10], axis=1), 1.0, atol=1e-14)


def test_dragless_point_mass_conserves_energy():
    _c, env, veh, x0 = _case("04")
    env = sixdof.Environment(env.earth, "point", "none", None)
    _t, X = sixdof.simulate(env, veh, x0, 30.0, 0.05)
    mu = 3.986004418e14
    e = 0.5 * np.sum(X[:, 3:6] ** 2, axis=1) - mu / np.linalg.norm(X[:, 0:3], axis=1)
    assert np.max(np.abs(e - e[0])) < 1e-9 * mu / np.linalg.norm(x0[0:3])


def test_step_function_is_a_casadi_function_and_converged():
    _c, env, veh, x0 = _case("08")
    f = sixdof.step_function(env, veh, 0.01)
    x1 = np.asarray(f(x0, 0.0)).ravel()
    assert x1.shape == (14,) and np.all(np.isfinite(x1))
    _, Xa = sixdof.simulate(env, veh, x0, 5.0, 0.01)
    _, Xb = sixdof.simulate(env, veh, x0, 5.0, 0.005)
    assert np.max(np.abs(Xa[-1, 0:3] - Xb[-1, 0:3])) < 1e-6      # m


def test_simulate_rejects_partial_steps():
    _c, env, veh, x0 = _case("01")
    with pytest.raises(ValueError):
        sixdof.simulate(env, veh, x0, 1.005, 0.01)
