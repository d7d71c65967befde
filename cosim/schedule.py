"""The call lists of one communication step, derived from the dependency graph.

`build_schedule` turns the graph's orders (`cosim.graph.DependencyGraph`) and the per-instance
closures (setters, getters, steppers, loop solvers) into flat lists the master calls in order. It
is the one place that decides which FMI call happens when; the master only runs the lists.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from cosim.graph import DependencyGraph
from cosim.system import PORT_NAME

logger = logging.getLogger(__name__)

Call = Callable[[float], None]


@dataclass
class Schedule:
    """What the master calls per communication step.

    Attributes
    ----------
    first_before, first_after : list of callable
        Communication-point calls before / after the controller exchange at the first point
        (every node of the communication order).
    before, after : list of callable
        The same from the second point on (Gauss-Seidel leaves out what cannot have changed).
    step_ops : list of callable
        The stepping phase, flattened (Jacobi: input setters, then doStep + getters per FMU;
        Gauss-Seidel: setters, doStep, getters per FMU in stepping order).
    needed : list of str
        The communication-order nodes evaluated from the second point on.
    """

    first_before: list[Call] = field(default_factory=list)
    first_after: list[Call] = field(default_factory=list)
    before: list[Call] = field(default_factory=list)
    after: list[Call] = field(default_factory=list)
    step_ops: list[Call] = field(default_factory=list)
    needed: list[str] = field(default_factory=list)


def build_schedule(
    graph: DependencyGraph,
    instances: list[str],
    setters: Mapping[str, list[Call]],
    getters: Mapping[str, list[Call]],
    steppers: Mapping[str, Call],
    loop_solvers: Mapping[str, Call],
    sources: Mapping[str, set[str]],
    algorithm: str,
    skip_redundant: bool,
) -> Schedule:
    """Build the call lists of one step.

    Parameters
    ----------
    graph : DependencyGraph
    instances : list of str
        Instance names in declaration order (Jacobi stepping order).
    setters, getters : mapping of instance to list of callable
    steppers : mapping of instance to callable
    loop_solvers : mapping of instance to callable
        For each member of an algebraic loop, the loop's solver (the same object for every
        member): it replaces the members' own communication-point calls.
    sources : mapping of instance to set of str
        The instances (or ``"port"``) feeding each instance's driven inputs.
    algorithm : str
        ``"gauss-seidel"`` or ``"jacobi"``.
    skip_redundant : bool
        Gauss-Seidel leaves out, from the second communication point on, what cannot have changed
        since the FMU's own step: an FMU whose driven inputs all come from FMUs stepped before it
        (e.g. the sensors after the plant) already holds consistent outputs at t_k, so it is not
        re-evaluated at the communication point; an FMU fed only by the controller or by such FMUs
        (the amplifiers) does not get the same inputs set again before its step. Loop members are
        always re-evaluated.
    """
    order = graph.communication_order
    comm = set(order)
    gs = graph.gauss_seidel_order
    pos = {n: i for i, n in enumerate(gs)}
    jacobi = algorithm == "jacobi"

    def calls(nodes: list[str]) -> tuple[list[Call], list[Call]]:
        before: list[Call] = []
        after: list[Call] = []
        seen_port = False
        emitted: set[int] = set()
        for node in nodes:
            if node == PORT_NAME:
                seen_port = True
                continue
            target = after if seen_port else before
            solver = loop_solvers.get(node)
            if solver is not None:
                if id(solver) not in emitted:
                    emitted.add(id(solver))
                    target.append(solver)
                continue
            target.extend(list(setters[node]) + list(getters[node]))
        return before, after

    first_before, first_after = calls(order)
    needed = list(order)
    if skip_redundant and not jacobi:
        keep: set[str] = set()
        for node in order:
            srcs = sources.get(node, set())
            if node == PORT_NAME or node in loop_solvers or any(
                src == PORT_NAME or src in keep or src == node or pos.get(src, -1) > pos[node]
                for src in srcs
            ):
                keep.add(node)
        needed = [n for n in order if n in keep]
    before, after = calls(needed)
    in_a = set(needed)
    step_ops: list[Call] = []
    if jacobi:
        step_ops.extend(f for n in instances if n not in comm for f in setters[n])
        for n in instances:
            step_ops.append(steppers[n])
            if n not in comm:
                step_ops.extend(getters[n])
    else:
        for n in gs:
            srcs = sources.get(n, set())
            must_set = (not skip_redundant or n not in in_a
                        or any(pos.get(src, len(gs)) < pos[n] for src in srcs if src != PORT_NAME))
            if must_set:
                step_ops.extend(setters[n])
            step_ops.append(steppers[n])
            step_ops.extend(getters[n])
    logger.debug("communication point: first %s, then %s", order, needed)
    return Schedule(first_before, first_after, before, after, step_ops, needed)


def final_point_calls(
    graph: DependencyGraph,
    setters: Mapping[str, list[Call]],
    getters: Mapping[str, list[Call]],
    stopped: str,
) -> list[Call]:
    """Communication-point calls after instance ``stopped`` asked to terminate: every node's
    setters and getters, in order, except the stopped instance's setters (it only answers gets),
    without the controller and without iterating loops."""
    out: list[Call] = []
    for node in graph.communication_order:
        if node == PORT_NAME:
            continue
        if node != stopped:
            out.extend(setters[node])
        out.extend(getters[node])
    return out


__all__ = ["Schedule", "build_schedule", "final_point_calls"]
