"""Compile module hierarchies of NEAT genomes into one batched numpy network.

An individual is a list of module genomes (earlier ones frozen, the last evolving).
They are merged into one feed-forward network: input pins and output nodes are
shared, hidden nodes are renamed per module (module index, key), and the
contributions of all modules into an output node are summed.  A network output is
the raw sum into its output node (output-node bias/response/activation are ignored;
HierGenome keeps them at 0/1/identity anyway).  Hidden node value =
activation(bias + response * sum(w * source)), as in neat-python.

Bitwise reproducibility: each node's sum is folded sequentially over its incoming
connections in canonical order (module index, then source key), one numpy
elementwise add per rank, with no padding; elementwise ufuncs on contiguous arrays
do not depend on the batch around an element.  So an individual's outputs are
bit-identical whether it is compiled alone or in any batch (no BLAS, no reductions).
Transcendental ufuncs (tanh, exp, ...) may differ in the last bit between CPUs whose
numpy SIMD dispatch differs; on one machine they are stable.
"""
from __future__ import annotations

import math

import numpy as np

from .genome import ControllerError

__all__ = ["BatchedNet", "compile_networks", "ACTIVATIONS"]

_SELU_LAMBDA = 1.0507009873554804934193349852946
_SELU_ALPHA = 1.6732632423543772848170429916717


def _inv(z):
    with np.errstate(divide="ignore", over="ignore"):
        r = 1.0 / z
    r[z == 0.0] = 0.0
    return r


def _exp_neg_part(z):
    return np.exp(np.minimum(z, 0.0)) - 1


#: numpy versions of neat-python's built-in activations (same formulas and clamps).
ACTIVATIONS = {
    "sigmoid": lambda z: 1.0 / (1.0 + np.exp(-np.clip(5.0 * z, -60.0, 60.0))),
    "tanh": lambda z: np.tanh(np.clip(2.5 * z, -60.0, 60.0)),
    "sin": lambda z: np.sin(np.clip(5.0 * z, -60.0, 60.0)),
    "gauss": lambda z: np.exp(-5.0 * np.clip(z, -3.4, 3.4) ** 2),
    "relu": lambda z: np.where(z > 0.0, z, 0.0),
    "elu": lambda z: np.where(z > 0.0, z, _exp_neg_part(z)),
    "lelu": lambda z: np.where(z > 0.0, z, 0.005 * z),
    "selu": lambda z: np.where(z > 0.0, _SELU_LAMBDA * z,
                               _SELU_LAMBDA * _SELU_ALPHA * _exp_neg_part(z)),
    "softplus": lambda z: 0.2 * np.log(1 + np.exp(np.clip(5.0 * z, -60.0, 60.0))),
    "identity": lambda z: z,
    "clamped": lambda z: np.clip(z, -1.0, 1.0),
    "inv": _inv,
    "log": lambda z: np.log(np.maximum(z, 1e-7)),
    "exp": lambda z: np.exp(np.clip(z, -60.0, 60.0)),
    "abs": np.abs,
    "hat": lambda z: np.maximum(0.0, 1 - np.abs(z)),
    "square": lambda z: z ** 2,
    "cube": lambda z: z ** 3,
}


_EMPTY_I = np.zeros(0, dtype=np.intp)
_EMPTY_F = np.zeros(0, dtype=np.float64)


class _Layer:
    """Nodes of one depth across the batch, sorted by descending fan-in.

    records: (b, slot_or_output, [src slot arrays], [weight arrays], fan_in[, bias,
    response, activation]); the parts of a node concatenate to its incoming list in
    canonical order.  src/w: (C,) gather indices into the flat value buffer and
    weights, rank-major: rank r holds the r-th incoming connection of the first
    counts[r] nodes.
    """
    __slots__ = ("src", "w", "ranks", "n", "bias", "resp", "groups", "dst")

    def __init__(self, records, n_slots, dst_stride, hidden):
        records.sort(key=lambda r: -r[4])                     # stable
        self.n = len(records)
        fans = np.fromiter((r[4] for r in records), dtype=np.intp, count=self.n)
        rows = np.fromiter((r[0] for r in records), dtype=np.intp, count=self.n)
        n_max = int(fans.max()) if self.n else 0
        if n_max:
            src = np.concatenate([p for r in records for p in r[2]])
            w = np.concatenate([p for r in records for p in r[3]])
            ladder = np.arange(n_max, dtype=np.intp)
            rank = np.concatenate([ladder[:f] for f in fans.tolist()])
            src = src + np.repeat(rows * n_slots, fans)
            order = np.argsort(rank, kind="stable")           # keeps node order per rank
            self.src, self.w = src[order], w[order]
            counts = np.bincount(rank, minlength=n_max)
            offsets = np.concatenate(([0], np.cumsum(counts)[:-1]))
            self.ranks = [(int(o), int(c)) for o, c in zip(offsets, counts)]
        else:
            self.src, self.w, self.ranks = _EMPTY_I, _EMPTY_F, []
        self.dst = rows * dst_stride + np.fromiter((r[1] for r in records), dtype=np.intp,
                                                   count=self.n)
        if hidden:
            self.bias = np.fromiter((r[5] for r in records), dtype=np.float64, count=self.n)
            resp = np.fromiter((r[6] for r in records), dtype=np.float64, count=self.n)
            self.resp = None if np.all(resp == 1.0) else resp      # 1.0 * s == s exactly
            acts = [r[7] for r in records]
            names = sorted(set(acts))
            if len(names) == 1:
                self.groups = [(ACTIVATIONS[names[0]], None)]
            else:
                arr = np.asarray(acts)
                self.groups = [(ACTIVATIONS[n], np.flatnonzero(arr == n)) for n in names]

    def sums(self, values):
        """(n,) sequential per-node sums of w * values[src]."""
        prod = values.take(self.src)
        prod *= self.w
        s = np.zeros(self.n)
        if self.ranks:
            c0 = self.ranks[0][1]
            s[:c0] = prod[:c0]
            for off, c in self.ranks[1:]:
                s[:c] += prod[off:off + c]
        return s

    def activations(self, s):
        z = s if self.resp is None else self.resp * s
        z = z + self.bias
        if self.groups[0][1] is None:
            return self.groups[0][0](z)
        out = np.empty_like(z)
        for f, idx in self.groups:
            out[idx] = f(z[idx])
        return out


class BatchedNet:
    """Compiled batch of merged networks; see compile_networks.

    Attributes: n_individuals (B), n_inputs, n_outputs, n_layers (hidden depths),
    n_hidden (per individual, after pruning), n_connections (per individual).
    """

    def __init__(self, n_individuals, n_inputs, n_outputs, n_slots, layers, out_layer,
                 n_hidden, n_connections):
        self.n_individuals = n_individuals
        self.n_inputs = n_inputs
        self.n_outputs = n_outputs
        self._n_slots = n_slots
        self._layers = layers
        self._out = out_layer
        self.n_layers = len(layers)
        self.n_hidden = n_hidden
        self.n_connections = n_connections

    def activate(self, x) -> np.ndarray:
        """x: (B, n_inputs) float64, row b for individual b -> (B, n_outputs) float64."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (self.n_individuals, self.n_inputs):
            raise ValueError(f"activate: expected shape {(self.n_individuals, self.n_inputs)}, "
                             f"got {x.shape}")
        values = np.empty((self.n_individuals, self._n_slots))
        values[:, :self.n_inputs] = x
        values[:, self.n_inputs] = 0.0          # source of exposed nodes of disabled modules
        flat = values.reshape(-1)
        for layer in self._layers:
            flat[layer.dst] = layer.activations(layer.sums(flat))
        out = np.zeros(self.n_individuals * self.n_outputs)
        if self._out.n:
            out[self._out.dst] = self._out.sums(flat)
        return out.reshape(self.n_individuals, self.n_outputs)


def _extract(genome, n_module_inputs, n_outputs, where):
    """Enabled connections sorted by key and hidden-node attributes of one module.

    The connections are checked in bulk (sets of sources and targets); only a genome that fails
    goes through :func:`_first_bad_connection`, which names its first bad connection in key order."""
    nodes, connections = genome.nodes, genome.connections
    keys = sorted([k for k, cg in connections.items() if cg.enabled])   # (sorting (key, w) pairs: 2x slower)
    weights = [float(connections[k].weight) for k in keys]
    ins = {k[0] for k in keys}
    outs = {k[1] for k in keys}
    if not (all(map(math.isfinite, weights))
            and all(o >= 0 and (o < n_outputs or o in nodes) for o in outs)
            and all(-i <= n_module_inputs if i < 0 else (i >= n_outputs and i in nodes) for i in ins)):
        _first_bad_connection(genome, n_module_inputs, n_outputs, where)
    conns = [(k[0], k[1], w) for k, w in zip(keys, weights)]
    hidden = {}
    for k, ng in nodes.items():
        if k < n_outputs:
            continue
        if ng.aggregation != "sum":
            raise ControllerError(f"{where} node {k}: unsupported aggregation {ng.aggregation!r}")
        if ng.activation not in ACTIVATIONS:
            raise ControllerError(f"{where} node {k}: unknown activation {ng.activation!r}")
        bias, resp = float(ng.bias), float(ng.response)
        if not (math.isfinite(bias) and math.isfinite(resp)):
            raise ControllerError(f"{where} node {k}: bias/response not finite")
        hidden[k] = (bias, resp, ng.activation)
    return conns, hidden


def _first_bad_connection(genome, n_module_inputs, n_outputs, where):
    """Raise ControllerError for the first (in key order) enabled connection of genome that is bad."""
    for key in sorted(genome.connections):
        cg = genome.connections[key]
        if not cg.enabled:
            continue
        i, o = key
        w = float(cg.weight)
        if not math.isfinite(w):
            raise ControllerError(f"{where} connection {i}->{o}: weight {w!r} is not finite")
        if o < 0:
            raise ControllerError(f"{where} connection {i}->{o}: connection into input pin")
        if o >= n_outputs and o not in genome.nodes:
            raise ControllerError(f"{where} connection {i}->{o}: dangling, no node {o}")
        if i < 0:
            if -i > n_module_inputs:
                raise ControllerError(f"{where} connection {i}->{o}: dangling, no input pin {i} "
                                      f"(module has {n_module_inputs} inputs)")
        elif i < n_outputs:
            raise ControllerError(f"{where} connection {i}->{o}: connection out of output node")
        elif i not in genome.nodes:
            raise ControllerError(f"{where} connection {i}->{o}: dangling, no node {i}")
    raise AssertionError(f"{where}: the bulk check found a bad connection that the first_bad loop did not")


class _Plan:
    """Merged, pruned, slotted network of some modules of one individual.

    hidden: [(depth, slot, src slots, weights, bias, response, activation)];
    out: {output: (src slots, weights)}; slots of hidden nodes start at slot_base.
    """
    __slots__ = ("hidden", "out", "n_hidden", "n_connections")

    def __init__(self, hidden, out, n_hidden, n_connections):
        self.hidden, self.out = hidden, out
        self.n_hidden, self.n_connections = n_hidden, n_connections


def compile_networks(individuals, n_inputs: int, n_outputs: int, *,
                     module_enabled=None, exposed=None) -> BatchedNet:
    """Merge each individual's module genomes and compile the batch.

    individuals: B lists of M genomes each (module order; same M for all).
    n_inputs / n_outputs: shared pins (keys -1..-n_inputs and 0..n_outputs-1).
    module_enabled: M bools (default all True); a disabled module contributes nothing
      (and hidden nodes it exposes read as 0).
    exposed: optional M lists of (source_module, hidden_key): module m's extra input
      pin -(n_inputs + 1 + j) reads the activation of hidden node hidden_key of the
      earlier module source_module (so module m's genome has n_inputs + len(exposed[m])
      inputs).  Only enabled connections count; nodes not on a path to an output are
      dropped.  Raises ControllerError for dangling/cyclic/invalid genes.
    """
    individuals, enabled, exposed = _check_arguments(individuals, module_enabled, exposed)
    merger = _Merger(n_inputs, n_outputs, enabled, exposed)
    per_layer, out_records, n_hidden, n_conns = {}, [], [], []
    for b, ind in enumerate(individuals):
        plans = merger.plans(ind, b)
        for p in plans:
            for depth, slot, src, w, bias, resp, act in p.hidden:
                per_layer.setdefault(depth, []).append(
                    (b, slot, (src,), (w,), len(src), bias, resp, act))
        for o in range(n_outputs):
            fan = [p.out[o] for p in plans if o in p.out]
            if fan:
                out_records.append((b, o, [f[0] for f in fan], [f[1] for f in fan],
                                    sum(len(f[0]) for f in fan)))
        n_hidden.append(sum(p.n_hidden for p in plans))
        n_conns.append(sum(p.n_connections for p in plans))
    n_slots = merger.slot_base + max(n_hidden, default=0)
    layers = [_Layer(per_layer[d], n_slots, n_slots, True) for d in sorted(per_layer)]
    out_layer = _Layer(out_records, n_slots, n_outputs, False)
    return BatchedNet(len(individuals), n_inputs, n_outputs, n_slots, layers, out_layer,
                      n_hidden, n_conns)


def _check_arguments(individuals, module_enabled, exposed):
    """(individuals as lists, M enabled flags, M exposed lists), or ValueError."""
    individuals = [list(ind) for ind in individuals]
    if not individuals:
        raise ValueError("compile_networks: no individuals")
    n_mod = len(individuals[0])
    if any(len(ind) != n_mod for ind in individuals):
        raise ValueError("compile_networks: every individual needs the same number of modules")
    enabled = [True] * n_mod if module_enabled is None else [bool(e) for e in module_enabled]
    exposed = [[] for _ in range(n_mod)] if exposed is None else [list(e) for e in exposed]
    if len(enabled) != n_mod or len(exposed) != n_mod:
        raise ValueError(f"compile_networks: module_enabled/exposed need {n_mod} entries")
    for m, ex in enumerate(exposed):
        for sm, key in ex:
            if not 0 <= sm < m:
                raise ValueError(f"compile_networks: module {m} exposes a node of module {sm}, "
                                 f"which is not an earlier module")
    return individuals, enabled, exposed


class _Merger:
    """Plans the merged network of each individual of one compile_networks call.

    Slots: 0..n_inputs-1 the input pins, n_inputs the constant 0, hidden nodes from
    ``slot_base``. Hidden nodes are named (module index, key). A module genome's edges
    are extracted once per call (cached by genome identity), and a frozen prefix shared by
    many individuals is planned once.
    """

    def __init__(self, n_inputs, n_outputs, enabled, exposed):
        self.n_inputs, self.n_outputs = n_inputs, n_outputs
        self.enabled, self.exposed = enabled, exposed
        self.zero = n_inputs                         # slot of the constant 0
        self.slot_base = n_inputs + 1
        self._parts, self._prefixes = {}, {}
        # Frozen prefix shared by many individuals: plan it once, unless the last module
        # reads exposed prefix nodes (then pruning/depths depend on it: plan jointly).
        self._split = len(enabled) >= 2 and not exposed[-1]

    def plans(self, ind, b) -> list:
        """The _Plans of individual ``b`` (module genomes ``ind``): one, or the shared prefix
        and the last module."""
        enabled, base = self.enabled, self.slot_base
        pairs = [(m, g) for m, g in enumerate(ind) if enabled[m]]
        if not self._split:
            return [self._plan(pairs, base, b)]
        key = tuple(id(g) for g in ind[:-1])
        pre = self._prefixes.get(key)
        if pre is None:
            pre = self._prefixes[key] = self._plan(pairs[:-1] if enabled[-1] else pairs, base, b)
        return [pre, self._plan(pairs[-1:], base + pre.n_hidden, b)] if enabled[-1] else [pre]

    def _module_part(self, genome, m):
        """Cached incoming connections {dst: ([src], [w])} (in key order), hidden attrs (ids (module,
        key)) and whether any source is a hidden node, of module m."""
        hit = self._parts.get((id(genome), m))
        if hit is None:
            n_inputs, n_outputs, exposed = self.n_inputs, self.n_outputs, self.exposed
            conns, hidden = _extract(genome, n_inputs + len(exposed[m]), n_outputs,
                                     f"module {m} genome {genome.key}")
            source = {}
            for i in {c[0] for c in conns}:
                if i < 0:
                    j = -i - 1
                    if j < n_inputs:
                        source[i] = j
                    else:
                        sm, skey = exposed[m][j - n_inputs]
                        source[i] = (sm, skey) if self.enabled[sm] else self.zero
                else:
                    source[i] = (m, i)
            incoming = {}
            for i, o, w in conns:
                fan = incoming.get(o)
                if fan is None:
                    fan = incoming[o] = ([], [])
                fan[0].append(source[i])
                fan[1].append(w)
            if any(o >= n_outputs for o in incoming):
                incoming = {(o if o < n_outputs else (m, o)): fan for o, fan in incoming.items()}
            from_hidden = any(isinstance(src, tuple) for src in source.values())
            hit = self._parts[(id(genome), m)] = (
                incoming, {(m, k): v for k, v in hidden.items()}, from_hidden, genome)  # genome: keeps id alive
        return hit

    def _plan(self, pairs, slot_base, b) -> _Plan:
        """The pruned, slotted network of modules ``pairs`` [(m, genome)] of individual b,
        hidden slots from ``slot_base``."""
        if len(pairs) == 1:
            incoming, attrs, from_hidden, _ = self._module_part(pairs[0][1], pairs[0][0])
        else:
            incoming, attrs, from_hidden = {}, {}, False
            for m, genome in pairs:
                part, hidden, part_from_hidden, _ = self._module_part(genome, m)
                attrs.update(hidden)
                from_hidden = from_hidden or part_from_hidden
                for dst, (srcs, ws) in part.items():
                    fan = incoming.get(dst)
                    if fan is None:
                        incoming[dst] = (list(srcs), list(ws))
                    else:
                        fan[0].extend(srcs)
                        fan[1].extend(ws)
        need = self._needed(incoming, attrs, b) if from_hidden else set()
        depth = _depths(need, incoming, b)
        order = sorted(need, key=lambda h: (depth[h], h))
        slot = {h: slot_base + i for i, h in enumerate(order)}

        def arrays(fan):
            srcs, ws = fan
            if from_hidden:
                srcs = [slot[s] if isinstance(s, tuple) else s for s in srcs]
            return np.array(srcs, dtype=np.intp), np.array(ws, dtype=np.float64)

        empty = ((), ())
        hidden = [(depth[h], slot[h]) + arrays(incoming.get(h, empty)) + attrs[h] for h in order]
        out = {o: arrays(incoming[o]) for o in range(self.n_outputs) if o in incoming}
        n_conns = sum(len(r[2]) for r in hidden) + sum(len(v[0]) for v in out.values())
        return _Plan(hidden, out, len(order), n_conns)

    def _needed(self, incoming, attrs, b) -> set:
        """The hidden nodes on a path to an output; ControllerError for one that does not exist."""
        empty = ((), ())
        need, stack = set(), [o for o in range(self.n_outputs) if o in incoming]
        while stack:
            for src in incoming.get(stack.pop(), empty)[0]:
                if isinstance(src, tuple) and src not in need:
                    if src not in attrs:
                        raise ControllerError(f"individual {b}: exposed/hidden node "
                                              f"{src[1]} of module {src[0]} does not exist")
                    need.add(src)
                    stack.append(src)
        return need


def _depths(nodes, incoming, b):
    """Longest-path depth (inputs 0) of each hidden node; ControllerError on a cycle.
    incoming: {node: ([src], [w])}."""
    depth, empty = {}, ((), ())
    for root in nodes:
        if root in depth:
            continue
        stack, on_path = [(root, iter(incoming.get(root, empty)[0]))], {root}
        while stack:
            node, it = stack[-1]
            advanced = False
            for src in it:
                if isinstance(src, tuple) and src not in depth:
                    if src in on_path:
                        raise ControllerError(f"individual {b}: cycle through hidden node "
                                              f"{src[1]} of module {src[0]}")
                    on_path.add(src)
                    stack.append((src, iter(incoming.get(src, empty)[0])))
                    advanced = True
                    break
            if not advanced:
                stack.pop()
                on_path.discard(node)
                depth[node] = 1 + max((depth[s] for s in incoming.get(node, empty)[0]
                                       if isinstance(s, tuple)), default=0)
    return depth
