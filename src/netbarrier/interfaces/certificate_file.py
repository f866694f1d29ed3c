"""certificates.json: saving local certificates and re-validating them against a model.

Nothing read from the file is believed.  :func:`verify_saved_certificates` rebuilds each
program from the *model* (its controller, domain mode and options), checks that the saved
options are the model's (every mismatch is named), and re-validates the saved decision
vector with :func:`netbarrier.certificates.barrier.revalidate_local_barrier`.  A law that is not in
the model (a synthesized controller) is taken from the file only when the caller asks for it.
Within one call, an entry whose model part and certificate (decisions and claimed constants)
are the same as an earlier entry's reuses that verdict (:mod:`netbarrier.validate.memo`, in
memory only).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from ..enums import CertificateStatus
from ..options import CertificationOptions
from ..certificates.barrier import revalidate_local_barrier
from ..errors import ModelError
from ..math import Polynomial
from ..models.systems import make_controller
from ..validate.memo import remembered, verdict_memo

FORMAT = 3  # 3: the options are CertificationOptions (kappa and kinds narrowed to the search)
# options that say how a certificate was searched, not what it certifies: never a mismatch (kappa~
# is checked against the model's grid instead)
HOW_IT_WAS_FOUND = ("kappa", "solver", "margin_first", "solver_tolerance", "solver_max_iterations",
                    "stop_without_bound")


@dataclass(frozen=True)
class SavedCheck:
    """The verdict on one saved certificate: ``verified`` and a one-line ``message``.

    ``label`` names the certificate as ``"TYPE APPROACH"`` (its subsystem type and approach)."""

    label: str
    verified: bool
    message: str


def certificates_document(model, reports) -> dict:
    """The JSON document of every local certificate of ``reports``.

    Each entry keeps the full options (the kappa~ that won on a grid included), the
    controller's laws and whether it was synthesized (not in the model file), and, when
    verified, the barrier and its full-precision decision vector.
    """
    saved = {"netbarrier_certificates": FORMAT, "model": model.name, "model_file": model.path, "certificates": []}
    for rep in reports:
        for type_name, params, _, r in rep.locals:
            ctrl = model.controller_of(type_name, params, rep.controller)
            entry = {"type": type_name, "parameters": [list(p) for p in params], "approach": rep.approach,
                     "status": r.status.value, "reason": r.reason, "options": asdict(r.options),
                     "controller": {"name": rep.controller, "synthesized": ctrl.synthesized,
                                    "laws": [p.to_json() for p in ctrl.law]}}
            if r.verified:
                c = r.constants
                entry.update(r.barrier.to_json(), gamma=c.initial_level, psi=c.offset_sum, rho=c.gain_sum,
                             decisions=[float(v) for v in r.verification.decisions])
            saved["certificates"].append(entry)
    return saved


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
    params = tuple(tuple(p) for p in entry["parameters"])
    approach, label = entry["approach"], f"{entry['type']} {entry['approach']}"
    if (entry["type"], params) not in model.distinct_keys():
        raise ModelError(f"certificate {label} is for type {entry['type']!r} with parameters {dict(params)}, "
                         f"which the model {model.path} does not have")
    if entry["status"] != CertificateStatus.VERIFIED:
        return SavedCheck(label, False, f"saved as {entry['status']}, nothing to verify")
    sub, est = model.subsystem(entry["type"], params)
    saved_law = tuple(Polynomial.from_json(p) for p in entry["controller"]["laws"])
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
        if len(ctrl.law) != len(saved_law) or not all(a.equals(b) for a, b in zip(ctrl.law, saved_law)):
            return SavedCheck(label, False, f"the saved controller {entry['controller']['name']!r} differs from the "
                                            f"model's law of that name: the certificate is for another law")
    saved_options = CertificationOptions(**entry["options"])
    expected = expected_options(approach, synthesized)
    grid = model.kappa_values()
    mismatches = [f"{f.name}: certificate {_plain(getattr(saved_options, f.name))!r}, model "
                  f"{_plain(getattr(expected, f.name))!r}"
                  for f in fields(CertificationOptions) if f.name not in HOW_IT_WAS_FOUND
                  and getattr(saved_options, f.name) != getattr(expected, f.name)]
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


def _plain(value):
    """An option's value as the file writes it (an enum as its string, a tuple of enums as a tuple of strings)."""
    if isinstance(value, tuple):
        return tuple(_plain(v) for v in value)
    return getattr(value, "value", value)
