"""Certificate kinds per subsystem, each validated before use: the SOS barrier (static and
time-varying, approaches A and B), the SPSF of the estimation error, the input-bound check and
the tube.

May import every layer below: math, theory, conic, solvers, sos, validate, models.
"""
