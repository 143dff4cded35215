"""The error parameters the onboard navigation filter models, and their sizes (flight-software side:
the filter's own design model, not the truth catalogue; the assembly checks they match)."""
from __future__ import annotations

#: the error parameters the navigation filter models (seed §3.2.1: p̂ = (p̂_ã, p̂_ω, p̂_acs))
NAV_MODELED = ("gyro_sf", "gyro_nonortho", "gyro_ortho", "gyro_bias",
               "acc_sf", "acc_nonortho", "acc_ortho", "acc_bias",
               "acs_sf", "acs_ma", "acs_bias")

#: sizes of the modelled error blocks in the filter's design model
NAV_MODELED_SIZES = {"gyro_sf": 3, "gyro_nonortho": 6, "gyro_ortho": 3, "gyro_bias": 3,
                     "acc_sf": 3, "acc_nonortho": 6, "acc_ortho": 3, "acc_bias": 3,
                     "acs_sf": 3, "acs_ma": 3, "acs_bias": 3}

#: the aiding sensors' error parameters the filter estimates once the sensor is installed (issue 12):
#: star-tracker slowly varying error (tracker axes) and mounting misalignment (body axes), beacon range
#: and range-rate biases, altimeter scale factor
AIDING_MODELED = ("st_bias", "st_misalign", "bcn_range_bias", "bcn_rate_bias", "alt_sf")
AIDING_MODELED_SIZES = {"st_bias": 3, "st_misalign": 3, "bcn_range_bias": 1, "bcn_rate_bias": 1, "alt_sf": 1}
