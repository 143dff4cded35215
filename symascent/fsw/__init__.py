"""Flight software (seed §3.2): navigation, guidance (open loop + PEG), steering, attitude control.

Sees only what a flight computer would: IMU measurements, its own navigation state and memory,
stored vehicle data and targets.  Nothing here imports :mod:`symascent.truth`.
"""
