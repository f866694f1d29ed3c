"""The theorems as formulas (SPEC sections 3-4): finite-horizon bounds, the sum-to-max form,
the small-gain compositions and the table of events a guarantee bounds.

Pure arithmetic on numbers a certificate produced; may import :mod:`netbarrier.math` and the flat
modules (``errors``, ``options``) only.
"""
