"""Validation: the baseline LinCov insertion 3σ against the seed's published LinCov column.

Reference: Rose (2012) dissertation, Table 7.7 (baseline case, LC column, 3σ at MECO), inclination misprint
corrected as in design notes §6 (0.0068274° printed, 0.068274° by Tables 7.12/7.17 and linearity).

Each ratio ours/seed is pinned to its measured value within ±5 % (relative to the measured ratio): a model
change that moves one of them by more than that has to be looked at and the table below re-measured.
The speed ratio (1.139) is the one known difference to the seed.
"""
import json

import pytest

from symascent import lincov

#: ours / seed Table 7.7 LC, measured on the baseline (symascent 0.1.0, dt = 0.1 s)
MEASURED_RATIO = {"burn_time_s": 0.9877, "altitude_m": 1.0084, "speed_mps": 1.1388, "fpa_deg": 1.0021,
                  "inclination_deg": 1.0324, "raan_deg": 1.0315, "propellant_kg": 1.0002}
MARGIN = 0.05


def test_table_7_7_has_the_seed_values():
    """The reference numbers themselves, as printed in Rose (2012) Table 7.7 (LC column)."""
    assert lincov.SEED_TABLE_7_7_LC == {"burn_time_s": 4.81843, "altitude_m": 409.697, "speed_mps": 1.08708,
                                        "fpa_deg": 0.099958, "inclination_deg": 0.068274, "raan_deg": 0.151769,
                                        "propellant_kg": 44.0551}


@pytest.mark.parametrize("key", list(MEASURED_RATIO))
def test_insertion_3sigma_against_seed_table_7_7(lincov_case, key):
    """LC 3σ at MECO / Rose (2012) Table 7.7 LC within ±5 % of the measured ratio (was a factor-2 band)."""
    ins = lincov_case("baseline")[2]["insertion_3sigma"]
    r = ins[key] / lincov.SEED_TABLE_7_7_LC[key]
    print("ratio to seed LC (Table 7.7):", json.dumps({key: r}))
    assert abs(r / MEASURED_RATIO[key] - 1) <= MARGIN, (
        f"{key}: ours/seed Table 7.7 = {r:.4f}, measured {MEASURED_RATIO[key]:.4f}, tolerance ±{MARGIN:.0%}")
