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
"""

from __future__ import annotations

import logging
from collections import defaultdict

from cosim.errors import AlgebraicLoopError, SystemDefinitionError
from cosim.system import PORT_NAME, CheckedSystem, split_ref

logger = logging.getLogger(__name__)


class DependencyGraph:
    """Dependency analysis of a `CheckedSystem` (raises `AlgebraicLoopError` on a cycle)."""

    def __init__(self, checked: CheckedSystem) -> None:
        self.checked = checked
        sysdef = checked.system
        self.instances = list(checked.files)
        self.driven: dict[str, set[str]] = defaultdict(set)  # instance -> driven input names
        for c in sysdef.connections:
            inst, var = split_ref(c.target, "target")
            self.driven[inst].add(var)
        for ref in sysdef.commands.values():
            inst, var = split_ref(ref, "command")
            self.driven[inst].add(var)
        self.edges: dict[str, list[str]] = defaultdict(list)
        for c in sysdef.connections:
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
                self.edges[mref].append(port_var)
            self.edges[port_var].append(ref)
        self._check_cycles()
        self.communication_order = self._communication_order()
        self.gauss_seidel_order = self._gauss_seidel_order()

    # -- helpers -----------------------------------------------------------------------------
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
                        via = " (through the controller port, which is direct feedthrough)" if any(
                            c.startswith(PORT_NAME + ".") for c in cycle) else ""
                        raise AlgebraicLoopError(
                            f"algebraic loop between FMU instances {', '.join(fmus)}{via}: "
                            f"{' -> '.join(cycle)}; break it with an FMU output that has no direct "
                            "feedthrough (a state or a delay)",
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

        for c in sysdef.connections:
            si, sv = split_ref(c.source, "source")
            ti, tv = split_ref(c.target, "target")
            if si in member and ti in member and si != ti and self.depends_on_driven(si, sv) and feeds_df(ti, tv):
                succ[si].add(ti)
        if has_port:
            for ref in sysdef.measured.values():
                si, sv = split_ref(ref, "measured")
                if si in member and self.depends_on_driven(si, sv):
                    succ[si].add(PORT_NAME)
            for ref in sysdef.commands.values():
                ti, tv = split_ref(ref, "command")
                if ti in member and feeds_df(ti, tv):
                    succ[PORT_NAME].add(ti)
        order = _toposort(nodes, succ)
        if order is None:
            raise SystemDefinitionError(
                "the direct-feedthrough outputs of instances "
                f"{', '.join(sorted(member))} need more than one evaluation per communication point "
                "(no variable-level loop, but an instance-level one); split one FMU or remove a "
                "direct dependency"
            )
        logger.debug("communication-point order: %s", order)
        return order

    def _gauss_seidel_order(self) -> list[str]:
        given = self.checked.settings.order
        if given is not None:
            return list(given)
        succ: dict[str, set[str]] = defaultdict(set)
        df_in: dict[str, set[str]] = defaultdict(set)  # node -> sources feeding it a feedthrough output
        for c in self.checked.system.connections:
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
