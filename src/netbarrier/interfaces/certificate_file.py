"""certificates.json: saving certificates of every kind and re-validating them against a model.

Nothing read from the file is believed.  :func:`verify_saved_certificates` rebuilds each
program from the *model* (its controller, domain mode and options), checks that the saved
options are the model's (every mismatch is named), and re-validates the saved decision
vector with :func:`netbarrier.certificates.barrier.revalidate_local_barrier`.  A kind without a
decision vector (the grid of one subsystem, the tube of the whole network) is recomputed from the
model with the same options and validated as in a run; the saved bound is a claim, verified only
when the recomputed, validated bound is not above it.  A law that is not in
the model (a synthesized controller) is taken from the file only when the caller asks for it.
Within one call, an entry whose model part and certificate (decisions and claimed constants)
are the same as an earlier entry's reuses that verdict (:mod:`netbarrier.validate.memo`, in
memory only).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from ..enums import CertificateKind, CertificateStatus
from ..options import BARRIER_KINDS, CertificationOptions
from ..certificates.barrier import revalidate_local_barrier
from ..errors import ModelError
from ..math import Polynomial
from ..models.systems import make_controller
from ..validate.memo import remembered, verdict_memo
from .functions import expression_from_json

FORMAT = 4  # 4: every kind (entries carry "kind"; the network tube is an entry of its own)
# options that say how a certificate was searched, not what it certifies: never a mismatch (kappa~
# is checked against the model's grid instead)
HOW_IT_WAS_FOUND = ("kappa", "solver", "margin_first", "solver_tolerance", "solver_max_iterations",
                    "stop_without_bound", "grid_time_budget_s", "time_budget_s", "target_failure",
                    "strategy_inputs")


@dataclass(frozen=True)
class SavedCheck:
    """The verdict on one saved certificate: ``verified`` and a one-line ``message``.

    ``label`` names the certificate as ``"TYPE APPROACH"`` (its subsystem type and approach)."""

    label: str
    verified: bool
    message: str


def certificates_document(model, reports) -> dict:
    """The JSON document of every certificate of ``reports``.

    Each local entry (a search that ran: an unavailable one is left out) keeps its kind, the full options
    (the kappa~ that won on a grid included), the controller's laws and whether it was synthesized (not in
    the model file), and, when verified, a barrier's polynomial and full-precision decision vector, or a
    grid's bound, sizes and partition.  A
    network tube with a validated bound below 1 is an entry of its own (kind ``tube``: its bound and
    truncation).
    """
    saved = {"netbarrier_certificates": FORMAT, "model": model.name, "model_file": model.path, "certificates": []}
    for rep in reports:
        for type_name, params, _, r in rep.locals:
            if r.status is CertificateStatus.UNAVAILABLE:  # not searched (e.g. the tube met the target): no certificate
                continue
            ctrl = model.controller_of(type_name, params, rep.controller)
            entry = {"kind": r.options.kind.value, "type": type_name, "parameters": [list(p) for p in params],
                     "approach": rep.approach, "status": r.status.value, "reason": r.reason,
                     "options": asdict(r.options), "controller": _controller_entry(rep.controller, ctrl)}
            if r.verified and r.options.kind in BARRIER_KINDS:
                c = r.constants
                entry.update(r.barrier.to_json(), gamma=c.initial_level, psi=c.offset_sum, rho=c.gain_sum,
                             decisions=[float(v) for v in r.verification.decisions])
            elif r.verified:  # the grid: its bound and the partition that gave it (verify rebuilds that partition)
                entry.update(bound=r.bound, cells=r.cells, entries=r.entries, edges=[list(e) for e in r.edges],
                             sigmas=r.sigmas)
            saved["certificates"].append(entry)
        if rep.tube is not None and rep.tube.verified and rep.tube.delta < 1:  # a tube that can back a guarantee
            synthesized = any(model.controller_of(t, p, rep.controller).synthesized for t, p, *_ in rep.locals)
            saved["certificates"].append({
                "kind": CertificateKind.TUBE.value, "approach": rep.approach, "status": rep.tube.status.value,
                "reason": rep.tube.reason, "controller": {"name": rep.controller, "synthesized": synthesized},
                "horizon": rep.tube.horizon, "domain": str(rep.tube.domain), "bound": rep.tube.delta,
                "truncation": getattr(rep.tube, "truncation", None)})
    return saved


def _controller_entry(name: str, ctrl) -> dict:
    return {"name": name, "synthesized": ctrl.synthesized, "laws": [p.to_json() for p in ctrl.law]}


def read_certificates(path) -> dict:
    """Load the certificate file at ``path`` (certificates.json) and check its format key.

    Raises :class:`~netbarrier.errors.ModelError` naming the file for anything unreadable, for
    another format and for a missing ``certificates`` list."""
    path = Path(path)
    try:
        saved = json.loads(path.read_text())
    except FileNotFoundError:
        raise ModelError(f"{path}: file not found") from None
    except (OSError, ValueError) as exc:
        raise ModelError(f"{path}: not a readable JSON certificate file ({exc})") from None
    if not isinstance(saved, dict) or saved.get("netbarrier_certificates") != FORMAT:
        raise ModelError(f"{path}: not a netbarrier certificate file of format {FORMAT} (key "
                         f"netbarrier_certificates); re-create it with `netbarrier synthesize`")
    if not isinstance(saved.get("certificates"), list):
        raise ModelError(f"{path}: key certificates: expected a list of certificate entries")
    return saved


def verify_saved_certificates(model, saved: dict, expected_options, trust_saved_controller: bool = False,
                              path: str = "certificates.json") -> list[SavedCheck]:
    """Re-validate every saved certificate against ``model``.

    Parameters
    ----------
    expected_options : callable ``(approach, synthesized) -> CertificationOptions``
        The options the model prescribes (its domain mode, degree, kappa~ grid's first value...).
    trust_saved_controller : bool
        Verify a certificate of a synthesized law (not in the model) with the law saved in the
        file (default False: such a certificate is refused, and the message says how to ask).
    model : Model
        The parsed model file the certificates must belong to (types, parameters, controllers, the
        kappa~ grid).
    saved : dict
        The certificate file's content, as :func:`read_certificates` returns it.
    path : str, optional
        The file's name, used only in error messages (default ``"certificates.json"``).
    """
    out = []
    with verdict_memo():  # the same certificate of the same model part listed twice: validated once
        for k, entry in enumerate(saved["certificates"]):
            try:
                out.append(_verify_entry(model, entry, expected_options, trust_saved_controller))
            except (KeyError, TypeError, ValueError) as exc:
                if isinstance(exc, ModelError):
                    raise
                raise ModelError(f"{path}: certificates[{k}] is malformed (missing or bad {exc})") from None
    return out


def _verify_entry(model, entry, expected_options, trust_saved_controller) -> SavedCheck:
    kind = CertificateKind.parse(entry["kind"], "kind")
    if kind is CertificateKind.TUBE:
        return _verify_network_tube(model, entry, expected_options)
    params = tuple(tuple(p) for p in entry["parameters"])
    approach, label = entry["approach"], f"{entry['type']} {entry['approach']}"
    if kind is not CertificateKind.BARRIER:
        label += f" ({kind.value})"
    if (entry["type"], params) not in model.distinct_keys():
        raise ModelError(f"certificate {label} is for type {entry['type']!r} with parameters {dict(params)}, "
                         f"which the model {model.path} does not have")
    if entry["status"] != CertificateStatus.VERIFIED:
        return SavedCheck(label, False, f"saved as {entry['status']}, nothing to verify")
    sub, est = model.subsystem(entry["type"], params)
    saved_law = tuple(expression_from_json(p) for p in entry["controller"]["laws"])  # SPEC 2.5.3: or a tree
    synthesized = bool(entry["controller"]["synthesized"])
    note = ""
    if synthesized:
        if not trust_saved_controller:
            return SavedCheck(label, False, "the certificate is for a synthesized controller that is not in the model "
                                            "file; pass --saved-controller to verify it with the law saved in the "
                                            "certificate file")
        ctrl = replace(make_controller(sub, est, saved_law, entry["controller"]["name"]), synthesized=True)
        note = " (controller taken from the certificate file, as asked)"
    else:
        ctrl = model.controller_of(entry["type"], params, entry["controller"]["name"])
        if len(ctrl.law) != len(saved_law) or not all(type(a) is type(b) and a.equals(b)
                                                      for a, b in zip(ctrl.law, saved_law)):
            return SavedCheck(label, False, f"the saved controller {entry['controller']['name']!r} differs from the "
                                            f"model's law of that name: the certificate is for another law")
    saved_options = CertificationOptions(**entry["options"])
    expected = expected_options(approach, synthesized)
    if kind is CertificateKind.GRID:
        return _verify_grid(entry, label, sub, est, ctrl, saved_options, expected.for_search(kind=kind), note)
    grid = model.kappa_values()
    mismatches = _option_mismatches(saved_options, expected)
    if saved_options.decay not in grid:
        mismatches.append(f"kappa: certificate {saved_options.decay!r}, model grid {list(grid)}")
    if mismatches:
        return SavedCheck(label, False, "the certificate does not match the model's options: " + "; ".join(mismatches))
    opts = replace(expected, kappa=saved_options.decay)
    claimed = {key: entry[key] for key in ("gamma", "psi", "rho")}
    result = remembered(revalidate_local_barrier, sub, est, ctrl, approach, opts, entry["decisions"], claimed)
    if result.verified and not Polynomial.from_json(entry).equals(result.barrier):
        return SavedCheck(label, False, "the saved barrier polynomial differs from the one its decisions define")
    return SavedCheck(label, result.verified, f"{result.status.value} ({result.reason}){note}")


def _option_mismatches(saved: CertificationOptions, expected: CertificationOptions) -> list[str]:
    """Every option (but how the search went) where the saved certificate's differs from the model's."""
    return [f"{f.name}: certificate {_plain(getattr(saved, f.name))!r}, model {_plain(getattr(expected, f.name))!r}"
            for f in fields(CertificationOptions) if f.name not in HOW_IT_WAS_FOUND
            and getattr(saved, f.name) != getattr(expected, f.name)]


def _recomputed(label: str, claimed, result, bound, theorem: str, note: str = "") -> SavedCheck:
    """The verdict on a saved bound ``claimed`` given the ``result`` recomputed from the model (its validated
    ``bound``, a callable read only when verified): verified when that bound is not above the claim."""
    if not result.verified:
        return SavedCheck(label, False, f"recomputed from the model: {result.status.value} ({result.reason})")
    bound = bound()
    if not isinstance(claimed, (int, float)) or isinstance(claimed, bool) or not bound <= claimed:
        return SavedCheck(label, False, f"the saved bound {claimed!r} is below the bound {bound:.6g} the model "
                                        f"gives (recomputed and validated)")
    return SavedCheck(label, True, f"recomputed from the model, nothing on disk believed: {theorem} bound "
                                   f"{bound:.6g}, saved {claimed:.6g}{note}")


def _verify_grid(entry, label, sub, est, ctrl, saved_options, expected, note) -> SavedCheck:
    """A saved grid certificate: the interval Markov chain of its saved partition rebuilt from the model under the
    model's options and validated (:func:`~netbarrier.certificates.grid.certify.recheck_grid`, as a cache hit is;
    SPEC 2.5), its bound then held against the claim."""
    from ..certificates.grid.certify import recheck_grid

    mismatches = _option_mismatches(saved_options, expected)
    if mismatches:
        return SavedCheck(label, False, "the certificate does not match the model's options: " + "; ".join(mismatches))
    result = recheck_grid(sub, est, ctrl, expected, entry["edges"], float(entry["sigmas"]), float("inf"))
    return _recomputed(label, entry["bound"], result, lambda: result.bound, "grid (SPEC 2.5)", note)


def _verify_network_tube(model, entry, expected_options) -> SavedCheck:
    """A saved network tube: recomputed from the model's network under the model's options (SPEC 2.4)."""
    from ..certificates.tube import best_network_tube

    approach, name = entry["approach"], entry["controller"]["name"]
    label = f"network {approach} (tube)"
    if entry["status"] != CertificateStatus.VERIFIED:
        return SavedCheck(label, False, f"saved as {entry['status']}, nothing to verify")
    if entry["controller"]["synthesized"]:
        return SavedCheck(label, False, "the tube is for a synthesized controller that is not in the model file: "
                                        "verify the controller directory with --saved-controller DIR")
    if entry["horizon"] != model.horizon:
        return SavedCheck(label, False, f"the tube is for horizon {entry['horizon']!r}, the model's is {model.horizon}")
    opts = expected_options(approach, False)
    if entry["domain"] != opts.domain.value:
        return SavedCheck(label, False, f"the tube is for domain {entry['domain']!r}, the model's is "
                                        f"{opts.domain.value!r}")
    try:
        network = model.network(name)
    except (KeyError, ModelError):
        return SavedCheck(label, False, f"the model has no controller {name!r} on every type")
    result = best_network_tube(network, model.horizon, opts.domain, opts.input_bounds, approach, opts.target_failure)
    return _recomputed(label, entry["bound"], result, lambda: result.delta, "tube (SPEC 2.4)")


def _plain(value):
    """An option's value as the file writes it (an enum as its string, a tuple of enums as a tuple of strings)."""
    if isinstance(value, tuple):
        return tuple(_plain(v) for v in value)
    return getattr(value, "value", value)
