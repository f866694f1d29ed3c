"""The whole network as one subsystem: the monolithic baseline of the compositional method.

:func:`merge_network` renames every variable of instance ``i`` to ``i_name`` and substitutes
each edge ``j -> i`` (``w_i[k] = h1_j(x_j)``, ``wh_i[k] = h1_j(xh_j)``) into the dynamics, the
estimator and the controller.  Internal inputs that no edge feeds (the platoon leader's
velocity) stay internal inputs over their ``W``.  The merged unsafe set is "some instance is in
its unsafe set": the union over instances ``i`` and pieces ``b`` of ``X_b,i[b] x prod_{j != i} X_j``,
so one barrier for the merged system bounds the same event as the sound union composition.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import block_diag

from ..errors import ModelError
from .network import Network
from .noise import GaussianNoise
from ..math import Polynomial
from ..math.sets import Box, BoxUnion
from .systems import Controller, Estimator, Subsystem, hat


def _renamed(poly: Polynomial, mapping: dict, space: tuple) -> Polynomial:
    zero = Polynomial.zero(space)
    return poly.compose({n: mapping.get(n, zero) for n in poly.variables})


def merge_network(network: Network, name: str = "network") -> tuple[Subsystem, Estimator, Controller]:
    """One subsystem, estimator and controller equivalent to the interconnected ``network``.

    Every variable is renamed ``INSTANCE_VAR`` and fed internal inputs are substituted;
    ``name`` is the merged subsystem's name.  Needs a controller on every instance and Gaussian
    noise models.
    """
    insts = network.instances
    if any(inst.controller is None for inst in insts):
        raise ModelError("merge_network needs a controller on every instance")
    if not all(isinstance(i.subsystem.process_noise_model, GaussianNoise) and
               isinstance(i.subsystem.measurement_noise_model, GaussianNoise) for i in insts):
        raise ModelError("merge_network supports Gaussian noise models only (their product is Gaussian)")
    tag = lambda inst, n: f"{inst.name}_{n}"  # noqa: E731
    fed = {(e.target, e.input): e for e in network.edges}
    x, u, w, s1, s2, ys = [], [], [], [], [], []
    for inst in insts:
        sub = inst.subsystem
        x += [tag(inst, n) for n in sub.states]
        u += [tag(inst, n) for n in sub.inputs]
        w += [tag(inst, n) for k, n in enumerate(sub.internal_inputs) if (inst.name, k) not in fed]
        s1 += [tag(inst, n) for n in sub.process_noise]
        s2 += [tag(inst, n) for n in sub.measurement_noise]
        ys += [tag(inst, n) for n in inst.estimator.measurements]
    space = tuple(x + u + w + s1 + s2)
    est_space = tuple(hat(n) for n in x) + tuple(u) + tuple(hat(n) for n in w) + tuple(ys)
    var = {n: Polynomial.variable(n, space) for n in space}
    est_var = {n: Polynomial.variable(n, est_space) for n in est_space}
    index = {inst.name: inst for inst in insts}
    dynamics, h1, h2, estimator, law = [], [], [], [], []
    for inst in insts:
        sub, est = inst.subsystem, inst.estimator
        true_map = {n: var[tag(inst, n)] for n in sub.states + sub.inputs + sub.process_noise + sub.measurement_noise}
        est_map = {hat(n): est_var[hat(tag(inst, n))] for n in sub.states}
        est_map.update({n: est_var[tag(inst, n)] for n in sub.inputs + est.measurements})
        for k, n in enumerate(sub.internal_inputs):
            edge = fed.get((inst.name, k))
            if edge is None:
                true_map[n], est_map[hat(n)] = var[tag(inst, n)], est_var[hat(tag(inst, n))]
                continue
            source = index[edge.source]
            src_sub = source.subsystem
            out = src_sub.internal_output[edge.output]
            true_map[n] = _renamed(out, {s: var[tag(source, s)] for s in src_sub.states}, space)
            est_map[hat(n)] = _renamed(out, {s: est_var[hat(tag(source, s))] for s in src_sub.states}, est_space)
        dynamics += [_renamed(f, true_map, space) for f in sub.dynamics]
        h1 += [_renamed(h, true_map, space) for h in sub.internal_output]
        h2 += [_renamed(h, true_map, space) for h in sub.measurement]
        estimator += [_renamed(f, est_map, est_space) for f in est.dynamics]
        law += [_renamed(p, est_map, est_space) for p in inst.controller.law]
    subs = [inst.subsystem for inst in insts]
    state_set = Box.product(x, [s.state_set for s in subs])
    unsafe = []
    for k, sub in enumerate(subs):
        for piece in sub.unsafe_set.boxes:
            unsafe.append(Box.product(x, [piece if j == k else s.state_set for j, s in enumerate(subs)]))
    free_w = [(inst, k) for inst in insts for k, _ in enumerate(inst.subsystem.internal_inputs)
              if (inst.name, k) not in fed]
    w_set = None
    if free_w:
        lower = [inst.subsystem.internal_input_set.lower[k] for inst, k in free_w]
        upper = [inst.subsystem.internal_input_set.upper[k] for inst, k in free_w]
        w_set = Box(tuple(w), lower, upper)

    def gaussian(models):
        return GaussianNoise(np.concatenate([m.mean for m in models]), block_diag(*[m.covariance for m in models]))

    merged = Subsystem(name, tuple(x), tuple(u), tuple(w), tuple(s1), tuple(s2), tuple(dynamics), tuple(h1),
                       tuple(h2), state_set, Box.product(u, [s.input_set for s in subs]), w_set,
                       Box.product(x, [s.initial_set for s in subs]), BoxUnion(tuple(unsafe)),
                       gaussian([s.process_noise_model for s in subs]),
                       gaussian([s.measurement_noise_model for s in subs]))
    gains = [inst.estimator.gain for inst in insts]
    gain = block_diag(*gains) if all(g is not None for g in gains) else None
    return merged, Estimator(tuple(ys), est_space, tuple(estimator), gain), Controller(tuple(law), "merged")
