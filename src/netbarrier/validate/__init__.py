"""Independent validation of certificates (SPEC section 5): the floating-point identity and Gram
checks, the falsifier and the exact rational re-check.

Re-derives every condition from the program and the decision values, never from the solver's
claims; may import :mod:`netbarrier.math`, :mod:`netbarrier.conic`, :mod:`netbarrier.sos` and
the flat modules.
"""
