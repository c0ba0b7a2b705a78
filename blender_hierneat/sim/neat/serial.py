"""Genome <-> plain-JSON dicts with strict validation on load (never pickle);
strict JSON text itself is :mod:`..util.jsonio`.

Genome dict layout (lists keep neat's dict insertion order, which matters for an
exact resume: mutation walks genes in that order)::

    {"key": 17, "fitness": 3.2 | null, "num_inputs": 83, "num_outputs": 31,
     "nodes": [{"key": 0, "bias": 0.0, "response": 1.0, "activation": "identity",
                "aggregation": "sum", "time_constant": 1.0}, ...],
     "connections": [{"in": -3, "out": 0, "weight": 0.5, "enabled": true,
                      "innovation": 12}, ...]}

Input pins are implicit (keys -1..-num_inputs); output nodes are 0..num_outputs-1.
"""
from __future__ import annotations

import math

from neat.attributes import BoolAttribute, FloatAttribute, StringAttribute

from ..util.jsonio import finite, is_int
from .genome import OUTPUT_NODE_ATTRIBUTES, ControllerError

__all__ = ["genome_to_dict", "genome_from_dict", "find_cycle", "MAX_GENES"]

#: Default limit on nodes + connections of one genome accepted by genome_from_dict.
MAX_GENES = 100_000

_CONN_FIELDS = ("in", "out", "weight", "enabled", "innovation")


def _genome_config(config):
    return getattr(config, "genome_config", config)


def _plain(value):
    if isinstance(value, bool) or isinstance(value, str):
        return value
    if isinstance(value, int):
        return int(value)
    return float(value)


def genome_to_dict(genome, config=None) -> dict:
    """Plain-JSON dict of a neat genome (every node/connection attribute).

    config (neat.Config or genome config), if given, records num_inputs/num_outputs so
    that loading checks the layout.  Raises ControllerError for a non-finite fitness.
    """
    fit = genome.fitness
    if fit is not None:
        fit = float(fit)
        if not math.isfinite(fit):
            raise ControllerError(f"genome {genome.key}: fitness {fit!r} is not finite")
    d = {"key": int(genome.key), "fitness": fit}
    if config is not None:
        gc = _genome_config(config)
        d["num_inputs"] = int(gc.num_inputs)
        d["num_outputs"] = int(gc.num_outputs)
    nodes = []
    for k, ng in genome.nodes.items():
        nd = {"key": int(k)}
        for a in ng._gene_attributes:
            nd[a.name] = _plain(getattr(ng, a.name))
        nodes.append(nd)
    conns = []
    for (a, b), cg in genome.connections.items():
        cd = {"in": int(a), "out": int(b)}
        for attr in cg._gene_attributes:
            cd[attr.name] = _plain(getattr(cg, attr.name))
        cd["innovation"] = int(cg.innovation)
        conns.append(cd)
    d["nodes"] = nodes
    d["connections"] = conns
    return d


def _finite(v, where: str) -> float:
    return finite(v, where, ControllerError)


def find_cycle(edges):
    """A list of nodes [n0, n1, ..., n0] forming a directed cycle, or None."""
    succ = {}
    for a, b in edges:
        succ.setdefault(a, []).append(b)
    state = {}                      # 1 = on stack, 2 = done
    for root in list(succ):
        if state.get(root):
            continue
        path, iters = [root], [iter(succ.get(root, ()))]
        state[root] = 1
        while path:
            nxt = next(iters[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                iters.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                iters.append(iter(succ.get(nxt, ())))
    return None


def genome_from_dict(d, config, *, max_genes: int = MAX_GENES):
    """Validated genome (of config.genome_type) from a genome_to_dict dict.

    config: neat.Config (or a genome config with a genome_type given via neat.Config).
    Raises ControllerError naming the node/connection for: non-numbers, NaN/Infinity,
    unknown or unsupported activation/aggregation, output nodes whose attributes differ
    from the fixed ones, missing output nodes, wrong input/output count, duplicate
    genes, dangling connections, connections into input pins or out of output nodes,
    cycles (among all connections, enabled or not: feed-forward genomes are acyclic),
    more than max_genes genes.
    """
    genome_type = getattr(config, "genome_type", None)
    gc = _genome_config(config)
    if genome_type is None:
        raise ControllerError("genome_from_dict needs a neat.Config (with genome_type)")
    g, fitness = _check_genome_header(d, gc, max_genes)
    genome = genome_type(d["key"])
    genome.fitness = fitness
    output_keys = set(gc.output_keys)
    for i, nd in enumerate(d["nodes"]):
        k, ng = _parse_node(nd, i, g, gc, genome.nodes, output_keys)
        genome.nodes[k] = ng
    absent = sorted(output_keys - set(genome.nodes))
    if absent:
        raise ControllerError(f"{g}: output node(s) {absent[:10]} missing "
                              f"(layout has {gc.num_outputs} outputs)")
    for i, cd in enumerate(d["connections"]):
        cg = _parse_connection(cd, i, g, gc, genome, output_keys)
        genome.connections[cg.key] = cg
    cycle = find_cycle(genome.connections)
    if cycle is not None:
        path = " -> ".join(str(n) for n in cycle)
        raise ControllerError(f"{g}: connections form a cycle {path} (feed-forward genomes "
                              f"must be acyclic, disabled connections included)")
    return genome


def _check_genome_header(d, gc, max_genes: int):
    """The genome's fields, key, layout and size; returns (its name for messages, its fitness)."""
    if not isinstance(d, dict):
        raise ControllerError(f"genome: expected a JSON object, got {type(d).__name__}")
    allowed = {"key", "fitness", "num_inputs", "num_outputs", "nodes", "connections"}
    missing = {"key", "nodes", "connections"} - set(d)
    if missing:
        raise ControllerError(f"genome: missing field(s) {sorted(missing)}")
    unknown = set(d) - allowed
    if unknown:
        raise ControllerError(f"genome: unknown field(s) {sorted(unknown)}")
    gkey = d["key"]
    if not is_int(gkey):
        raise ControllerError(f"genome: key must be an int, got {gkey!r}")
    g = f"genome {gkey}"
    for name, want in (("num_inputs", gc.num_inputs), ("num_outputs", gc.num_outputs)):
        if name in d and d[name] != want:
            raise ControllerError(f"{g}: {name} is {d[name]!r}, the layout needs {want}")
    nodes, conns = d["nodes"], d["connections"]
    if not isinstance(nodes, list) or not isinstance(conns, list):
        raise ControllerError(f"{g}: nodes and connections must be lists")
    if len(nodes) + len(conns) > max_genes:
        raise ControllerError(f"{g}: {len(nodes) + len(conns)} genes exceed the limit of {max_genes}")
    fitness = d.get("fitness")
    return g, (None if fitness is None else _finite(fitness, f"{g} fitness"))


def _parse_node(nd, i: int, g: str, gc, seen, output_keys: set):
    """(key, node gene) of node dict ``nd`` (the ``i``-th); ``seen``: the nodes parsed so far."""
    if not isinstance(nd, dict):
        raise ControllerError(f"{g} node #{i}: expected a JSON object")
    k = nd.get("key")
    if not is_int(k):
        raise ControllerError(f"{g} node #{i}: key must be an int, got {k!r}")
    where = f"{g} node {k}"
    if k < 0:
        raise ControllerError(f"{where}: negative keys are input pins, which are implicit")
    if k in seen:
        raise ControllerError(f"{where}: duplicate node")
    node_attrs = gc.node_gene_type._gene_attributes
    node_fields = {"key"} | {a.name for a in node_attrs}
    if set(nd) != node_fields:
        raise ControllerError(f"{where}: fields must be {sorted(node_fields)}, "
                              f"got {sorted(nd)}")
    ng = gc.node_gene_type(k)
    for a in node_attrs:
        setattr(ng, a.name, _node_attribute(a, nd[a.name], where, gc))
    if k in output_keys:
        for name, want in OUTPUT_NODE_ATTRIBUTES.items():
            if getattr(ng, name) != want:
                raise ControllerError(f"{where}: output node {name} must be {want!r}, "
                                      f"got {getattr(ng, name)!r}")
    return k, ng


def _node_attribute(a, v, where: str, gc):
    """Node attribute ``a``'s value ``v``, checked for its kind."""
    if a.name == "activation":
        if not isinstance(v, str) or not gc.activation_defs.is_valid(v):
            raise ControllerError(f"{where}: unknown activation {v!r}")
    elif a.name == "aggregation":
        if not isinstance(v, str) or not gc.aggregation_function_defs.is_valid(v):
            raise ControllerError(f"{where}: unknown aggregation {v!r}")
        if v != "sum":
            raise ControllerError(f"{where}: unsupported aggregation {v!r} (only 'sum')")
    elif isinstance(a, FloatAttribute):
        v = _finite(v, f"{where} {a.name}")
    elif isinstance(a, BoolAttribute) and not isinstance(v, bool):
        raise ControllerError(f"{where}: {a.name} must be true/false, got {v!r}")
    elif isinstance(a, StringAttribute) and not isinstance(v, str):
        raise ControllerError(f"{where}: {a.name} must be a string, got {v!r}")
    return v


def _parse_connection(cd, i: int, g: str, gc, genome, output_keys: set):
    """The connection gene of connection dict ``cd`` (the ``i``-th) between nodes of ``genome``."""
    if not isinstance(cd, dict):
        raise ControllerError(f"{g} connection #{i}: expected a JSON object")
    a, b = cd.get("in"), cd.get("out")
    if not is_int(a) or not is_int(b):
        raise ControllerError(f"{g} connection #{i}: in/out must be ints, got {a!r}, {b!r}")
    where = f"{g} connection {a}->{b}"
    if set(cd) != set(_CONN_FIELDS):
        raise ControllerError(f"{where}: fields must be {sorted(_CONN_FIELDS)}, got {sorted(cd)}")
    if (a, b) in genome.connections:
        raise ControllerError(f"{where}: duplicate connection")
    if b < 0:
        raise ControllerError(f"{where}: connection into input pin {b}")
    if b not in genome.nodes:
        raise ControllerError(f"{where}: dangling, target node {b} does not exist")
    if a < 0:
        if -a > gc.num_inputs:
            raise ControllerError(f"{where}: dangling, input pin {a} does not exist "
                                  f"(layout has {gc.num_inputs} inputs)")
    elif a not in genome.nodes:
        raise ControllerError(f"{where}: dangling, source node {a} does not exist")
    elif a in output_keys:
        raise ControllerError(f"{where}: connection out of output node {a}")
    inn = cd["innovation"]
    if not is_int(inn) or inn < 0:
        raise ControllerError(f"{where}: innovation must be an int >= 0, got {inn!r}")
    if not isinstance(cd["enabled"], bool):
        raise ControllerError(f"{where}: enabled must be true/false, got {cd['enabled']!r}")
    cg = gc.connection_gene_type((a, b), innovation=inn)
    cg.weight = _finite(cd["weight"], f"{where} weight")
    cg.enabled = cd["enabled"]
    return cg
