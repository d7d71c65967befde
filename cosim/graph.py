"""Direct-feedthrough analysis of a checked system: algebraic loops and evaluation orders.

Variable-level graph: a connection ``a -> b`` is an edge, an FMU output that its ModelStructure
declares as directly dependent on an input (or declares nothing, which FMI defines as "depends on
every input") gives ``input -> output`` edges, and the controller port -- sampled with zero-order
hold, u_k = f(y_k) -- gives ``measured -> command`` edges. A cycle is an algebraic loop.

Two orders are derived from it:

``communication_order``
    The nodes (FMU instances with a directly-dependent output on a driven input, and the controller
    port) that must be re-evaluated at each communication point t_k, in signal-flow order: for each,
    set its inputs and read its outputs, so that every output at t_k is consistent with the inputs
    at t_k before anything steps.
``gauss_seidel_order``
    The stepping order of Gauss-Seidel: a topological order of the instance-level connection graph
    (controller excluded: its commands are held over the step); a cycle (feedback between FMUs) is
    broken at the earliest-declared instance whose inputs from the cycle all come from outputs
    without direct feedthrough (it steps first, with the others' values at t_k).
    ``MasterSettings.order`` overrides it.

With ``loops = "solve"`` a cycle is not an error but an `AlgebraicLoop`: its members are evaluated
together at the communication point (`cosim.loops`) as one node of the communication order, in an
order that tears the fewest connections; the torn connections' values are iterated. A cycle
through the controller port is always an error (a controller is called once per step).
"""

from __future__ import annotations

import logging
from collections import defaultdict
from dataclasses import dataclass

from cosim.errors import AlgebraicLoopError, SystemDefinitionError
from cosim.fmi_types import TYPES
from cosim.system import PORT_NAME, CheckedSystem, Connection, split_ref

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class AlgebraicLoop:
    """A set of instances whose direct-feedthrough outputs depend on each other.

    Attributes
    ----------
    members : tuple of str
        The instances, in the order they are evaluated in one iteration.
    torn : tuple of Connection
        Connections into an instance evaluated before (or as) their source: their values are the
        iteration variables.
    cycle : tuple of str
        One variable-level cycle (``"inst.var"`` in signal-flow order), for messages.
    """

    members: tuple[str, ...]
    torn: tuple[Connection, ...]
    cycle: tuple[str, ...]

    @property
    def name(self) -> str:
        """``"loop a, b"`` for messages."""
        return f"algebraic loop between {', '.join(sorted(self.members))} ({' -> '.join(self.cycle)})"


class DependencyGraph:
    """Dependency analysis of a `CheckedSystem` (raises `AlgebraicLoopError` on a cycle)."""

    def __init__(self, checked: CheckedSystem) -> None:
        self.checked = checked
        sysdef = checked.system
        self.instances = list(checked.files)
        self.solve_loops = checked.settings.loops == "solve"
        self.loops: list[AlgebraicLoop] = []
        #: connections with element references resolved to whole variables ("a.y[2]" -> "a.y")
        self.connections = [Connection(self._base(c.source), self._base(c.target)) for c in sysdef.connections]
        self.driven: dict[str, set[str]] = defaultdict(set)  # instance -> driven input names
        for c in self.connections:
            inst, var = split_ref(c.target, "target")
            self.driven[inst].add(var)
        for ref in sysdef.commands.values():
            inst, var = split_ref(ref, "command")
            self.driven[inst].add(var)
        self.edges: dict[str, list[str]] = defaultdict(list)
        for c in self.connections:
            self.edges[c.source].append(c.target)
        for inst, fmu in checked.files.items():
            inputs = [v.name for v in fmu.variables.values() if v.causality == "input"]
            for v in fmu.variables.values():
                if v.causality != "output":
                    continue
                deps = inputs if v.depends_on is None else v.depends_on
                for d in deps:
                    self.edges[f"{inst}.{d}"].append(f"{inst}.{v.name}")
        for signal, ref in sysdef.commands.items():
            port_var = f"{PORT_NAME}.{signal}"
            for mref in sysdef.measured.values():
                self.edges[self._base(mref)].append(port_var)
            self.edges[port_var].append(ref)
        self._check_cycles()
        self.communication_order = self._communication_order()
        self.gauss_seidel_order = self._gauss_seidel_order()

    # -- helpers -----------------------------------------------------------------------------
    def _base(self, ref: str) -> str:
        """``inst.var`` of a reference that may name one array element."""
        s = self.checked.signal(ref, "signal")
        return f"{s.instance}.{s.info.name}"

    def loop_of(self, inst: str) -> AlgebraicLoop | None:
        """The algebraic loop ``inst`` belongs to, if any."""
        for loop in self.loops:
            if inst in loop.members:
                return loop
        return None

    def depends_on_driven(self, inst: str, output: str) -> bool:
        """True when output ``inst.output`` depends directly on a driven input of ``inst``."""
        v = self.checked.files[inst].variables[output]
        if v.causality != "output":
            return False
        driven = self.driven.get(inst, set())
        if v.depends_on is None:
            return bool(driven)
        return any(d in driven for d in v.depends_on)

    def _check_cycles(self) -> None:
        self._cycles: list[list[str]] = []
        white, grey, black = 0, 1, 2
        color: dict[str, int] = defaultdict(int)
        for root in list(self.edges):
            if color[root] != white:
                continue
            stack: list[tuple[str, int]] = [(root, 0)]
            path: list[str] = [root]
            color[root] = grey
            while stack:
                node, i = stack[-1]
                succ = self.edges.get(node, [])
                if i < len(succ):
                    stack[-1] = (node, i + 1)
                    nxt = succ[i]
                    if color[nxt] == grey:
                        cycle = path[path.index(nxt):] + [nxt]
                        fmus = sorted({c.split(".", 1)[0] for c in cycle} - {PORT_NAME})
                        through_port = any(c.startswith(PORT_NAME + ".") for c in cycle)
                        via = " (through the controller port, which is direct feedthrough)" if through_port else ""
                        if self.solve_loops and not through_port:
                            self._cycles.append(cycle)
                        elif self.solve_loops:
                            raise AlgebraicLoopError(
                                f"algebraic loop between FMU instances {', '.join(fmus)}{via}: "
                                f"{' -> '.join(cycle)}; loops = \"solve\" cannot iterate a controller "
                                "(it is called once per step): break the loop with an FMU output that has "
                                "no direct feedthrough (a state or a delay)",
                                cycle,
                            )
                        else:
                            raise AlgebraicLoopError(
                                f"algebraic loop between FMU instances {', '.join(fmus)}{via}: "
                                f"{' -> '.join(cycle)}; break it with an FMU output that has no direct "
                                "feedthrough (a state or a delay), or set loops = \"solve\" in [system] "
                                "to iterate it at each communication point",
                                cycle,
                            )
                    if color[nxt] == white:
                        color[nxt] = grey
                        stack.append((nxt, 0))
                        path.append(nxt)
                else:
                    color[node] = black
                    stack.pop()
                    path.pop()

    def _communication_order(self) -> list[str]:
        sysdef = self.checked.system
        nodes = [i for i in self.instances if any(
            self.depends_on_driven(i, v.name) for v in self.checked.files[i].variables.values())]
        has_port = bool(sysdef.commands) or bool(sysdef.measured)
        if has_port:
            nodes.append(PORT_NAME)
        member = set(nodes)
        succ: dict[str, set[str]] = defaultdict(set)

        def feeds_df(inst: str, var: str) -> bool:
            fmu = self.checked.files[inst]
            for v in fmu.variables.values():
                if v.causality == "output" and (v.depends_on is None or var in v.depends_on):
                    return True
            return False

        for c in self.connections:
            si, sv = split_ref(c.source, "source")
            ti, tv = split_ref(c.target, "target")
            if si in member and ti in member and (si != ti or self.solve_loops) and \
                    self.depends_on_driven(si, sv) and feeds_df(ti, tv):
                succ[si].add(ti)
        if has_port:
            for ref in sysdef.measured.values():
                si, sv = split_ref(self._base(ref), "measured")
                if si in member and self.depends_on_driven(si, sv):
                    succ[si].add(PORT_NAME)
            for ref in sysdef.commands.values():
                ti, tv = split_ref(ref, "command")
                if ti in member and feeds_df(ti, tv):
                    succ[PORT_NAME].add(ti)
        if self.solve_loops:
            order = self._order_with_loops(nodes, succ)
        else:
            order = _toposort(nodes, succ)
        if order is None:
            raise SystemDefinitionError(
                "the direct-feedthrough outputs of instances "
                f"{', '.join(sorted(member))} need more than one evaluation per communication point "
                "(no variable-level loop, but an instance-level one); split one FMU, remove a "
                "direct dependency, or set loops = \"solve\" in [system]"
            )
        logger.debug("communication-point order: %s", order)
        return order

    def _order_with_loops(self, nodes: list[str], succ: dict[str, set[str]]) -> list[str]:
        """Topological order of the condensation (each strongly connected set becomes a loop)."""
        components = _strongly_connected(nodes, succ)
        comp_of = {n: i for i, comp in enumerate(components) for n in comp}
        csucc: dict[int, set[int]] = defaultdict(set)
        for n in nodes:
            for m in succ.get(n, ()):
                if comp_of[m] != comp_of[n]:
                    csucc[comp_of[n]].add(comp_of[m])
        first = {i: min(nodes.index(n) for n in comp) for i, comp in enumerate(components)}
        ids = sorted(range(len(components)), key=first.__getitem__)
        corder = _toposort(ids, csucc)
        assert corder is not None, "a condensation is acyclic"
        order: list[str] = []
        for ci in corder:
            comp = components[ci]
            looped = len(comp) > 1 or comp[0] in succ.get(comp[0], ())
            if not looped:
                order.append(comp[0])
                continue
            members = self._loop(sorted(comp, key=nodes.index), succ)
            order.extend(members)
        return order

    def _loop(self, comp: list[str], succ: dict[str, set[str]]) -> list[str]:
        """Order the members of one loop, tear, and record it; returns the members in order."""
        if PORT_NAME in comp:
            raise AlgebraicLoopError(
                f"algebraic loop between FMU instances {', '.join(c for c in comp if c != PORT_NAME)} "
                "through the controller port, which is direct feedthrough; loops = \"solve\" cannot "
                "iterate a controller (it is called once per step): break the loop with an FMU output "
                "that has no direct feedthrough",
                list(comp),
            )
        remaining = list(comp)
        ordered: list[str] = []
        while remaining:
            # fewest inputs from members not yet evaluated (ties: declaration order)
            pick = min(remaining, key=lambda n: (sum(1 for m in remaining if m != n and n in succ.get(m, ())),
                                                  remaining.index(n)))
            ordered.append(pick)
            remaining.remove(pick)
        pos = {n: i for i, n in enumerate(ordered)}
        torn: list[Connection] = []
        for c in self.connections:
            si, sv = split_ref(c.source, "source")
            ti, tv = split_ref(c.target, "target")
            if si in pos and ti in pos and pos[si] >= pos[ti] and ti in succ.get(si, ()) and \
                    self.depends_on_driven(si, sv):
                torn.append(c)
        for c in torn:
            _, info = self.checked.var(c.target, "connection target")
            if TYPES[info.type].kind != "float":
                raise AlgebraicLoopError(
                    f"algebraic loop between {', '.join(ordered)}: the connection {c.source} -> "
                    f"{c.target} is {info.type}; loops = \"solve\" iterates Float64/Float32 values only: "
                    "tear the loop at a floating-point connection or break it with a state",
                    [c.source, c.target],
                )
        cycle = next((cy for cy in self._cycles if {x.split(".", 1)[0] for x in cy} <= set(comp)),
                     [f"{c.source} -> {c.target}" for c in torn])
        loop = AlgebraicLoop(tuple(ordered), tuple(torn), tuple(cycle))
        self.loops.append(loop)
        logger.debug("%s: evaluated in order %s, iterating %s", loop.name, ordered,
                     [f"{c.source}->{c.target}" for c in torn])
        return ordered

    def _gauss_seidel_order(self) -> list[str]:
        given = self.checked.settings.order
        if given is not None:
            return list(given)
        succ: dict[str, set[str]] = defaultdict(set)
        df_in: dict[str, set[str]] = defaultdict(set)  # node -> sources feeding it a feedthrough output
        for c in self.connections:
            si, sv = split_ref(c.source, "source")
            ti, _ = split_ref(c.target, "target")
            if si != ti:
                succ[si].add(ti)
                if self.depends_on_driven(si, sv):
                    df_in[ti].add(si)
        remaining = list(self.instances)
        order: list[str] = []
        while remaining:
            indeg = {n: 0 for n in remaining}
            for n in remaining:
                for m in succ[n]:
                    if m in indeg:
                        indeg[m] += 1
            ready = [n for n in remaining if indeg[n] == 0]
            if ready:
                pick = ready[0]
            else:
                # feedback between FMUs: break it where the older values come from outputs without
                # direct feedthrough (states), at the earliest-declared such instance
                state_fed = [n for n in remaining if not (df_in[n] & set(remaining))]
                pick = (state_fed or remaining)[0]
                logger.debug("Gauss-Seidel: feedback among %s broken at '%s'", remaining, pick)
            order.append(pick)
            remaining.remove(pick)
        logger.debug("Gauss-Seidel order: %s", order)
        return order


def _toposort(nodes: list[str], succ: dict[str, set[str]]) -> list[str] | None:
    indeg = {n: 0 for n in nodes}
    for n in nodes:
        for m in succ.get(n, ()):
            indeg[m] += 1
    ready = [n for n in nodes if indeg[n] == 0]
    out: list[str] = []
    while ready:
        n = ready.pop(0)
        out.append(n)
        for m in sorted(succ.get(n, ()), key=nodes.index):
            indeg[m] -= 1
            if indeg[m] == 0:
                ready.append(m)
    return out if len(out) == len(nodes) else None


def _strongly_connected(nodes: list[str], succ: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components (iterative), in discovery order."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    for root in nodes:
        if root in index:
            continue
        work: list[tuple[str, list[str]]] = [(root, sorted(succ.get(root, ()), key=nodes.index))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, todo = work[-1]
            if todo:
                nxt = todo.pop(0)
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, sorted(succ.get(nxt, ()), key=nodes.index)))
                elif nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    m = stack.pop()
                    on_stack.discard(m)
                    comp.append(m)
                    if m == node:
                        break
                out.append(comp)
    return out
