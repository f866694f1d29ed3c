"""The domain: noise models, subsystems with their estimators and controllers, networks and the
loaded model object.

Systems are objects; algorithms elsewhere take them.  May import :mod:`netbarrier.math`,
:mod:`netbarrier.theory` and the flat modules only (no solver, no SOS).
"""
