"""The choice between a network's box tube and its nonlinear tube (:mod:`.nonlinear`): :func:`better_tube`."""

from __future__ import annotations

__all__ = ["better_tube"]


def better_tube(box, network, horizon, domain, input_bounds):
    """The smaller verified of the network's box tube ``box`` and its nonlinear tube (same ``network``,
    ``horizon``, ``domain``, ``input_bounds``; :func:`~netbarrier.certificates.tube.certify_network_tubes` with
    ``truncation="nonlinear"``).  Where the nonlinear tube does not apply (a noise that is not additive) or does
    not verify (a remainder that blows up), ``box`` is returned with its one-line reason appended.

    .. math::  \\delta = \\min(\\delta_{\\mathrm{box}}, \\delta_{\\mathrm{nonlinear}})
    """
    from dataclasses import replace

    from ...errors import ModelError
    from .network import certify_network_tubes

    try:
        nl = certify_network_tubes(network, horizon, domain, input_bounds, truncation="nonlinear")
    except ModelError as exc:
        return replace(box, reason=f"{box.reason}; nonlinear tube: {exc}") if not box.verified else box
    if nl.verified and (not box.verified or nl.delta < box.delta):
        return nl
    if not box.verified:
        return replace(box, reason=f"{box.reason}; nonlinear tube: {nl.reason}")
    return box
