"""Truth models (seed §3.1): dynamics, environment, actuators, IMU, error parameters.

Nothing here imports :mod:`symascent.fsw`; the two meet only in :mod:`symascent.closedloop`.
"""
