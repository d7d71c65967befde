"""Layout of the master's signal bus: which value lives in which slot, what each instance reads and
writes, and what is recorded.

The bus is one float64 array (`SignalBus.bus`, a numpy view of a ctypes array the FMU getters write
into) with a slot per value an instance must read (sources of connections, measured signals,
recorded variables; an FMI 3 array takes consecutive slots, row-major) and per controller command.
The outputs of one instance are laid out in (type, value reference) order, so its Float64 outputs
are consecutive and read in place with one call. 64-bit integers also live, exactly, in the
parallel `Bus64` (same slot numbers), from which 64-bit inputs are set and 64-bit columns recorded.
"""

from __future__ import annotations

import logging
import math
from collections import defaultdict
from ctypes import c_double

import numpy as np

from cosim.checked_system import CheckedSystem, element_names
from cosim.fmi_types import exact_in_float64
from cosim.system import PORT_NAME, split_ref
from cosim.value_io import Bus64

logger = logging.getLogger(__name__)


class SignalBus:
    """The bus layout of a checked system (see the module docstring).

    Attributes
    ----------
    slot : dict of str to int
        First slot of every read variable (``"inst.var"``) and of every command (``"port.q1"``).
    reads : dict of str to dict of str to list of (variable, slot)
        Per instance and type, the variables read after each evaluation.
    writes : dict of str to dict of str to list of (variable, slot)
        Per instance and type, the inputs set and the slot of their source.
    sources : dict of str to set of str
        Per instance, the instances (or ``"port"``) its driven inputs come from.
    command_names : list of str
    command_start : int
        Slot of the first command (commands are consecutive).
    bus_c, bus
        The ctypes array and its numpy view.
    bus64 : Bus64 or None
        The exact 64-bit bus, when a 64-bit integer is read.
    record_columns : list of str
    record_slots : numpy.ndarray
    exact_columns : list of (column index, slot, type)
        Columns recorded exactly from `bus64`.
    column_types : dict of str to str
        Declared type of every recorded column.
    """

    def __init__(self, checked: CheckedSystem) -> None:
        sysdef = checked.system
        files = checked.files
        reads: dict[str, list[str]] = defaultdict(list)
        refs = [c.source for c in sysdef.connections] + list(sysdef.measured.values()) + list(sysdef.recorded)
        for ref in refs:
            s = checked.signal(ref, "variable")
            if s.info.name not in reads[s.instance]:
                reads[s.instance].append(s.info.name)
        slot: dict[str, int] = {}
        n = 0
        wide = False
        self.reads: dict[str, dict[str, list[tuple[str, int]]]] = {}
        for inst in files:
            variables = files[inst].variables
            by_type: dict[str, list[tuple[str, int]]] = defaultdict(list)
            for var in sorted(reads.get(inst, []), key=lambda v: (variables[v].type, variables[v].vr)):
                vtype = variables[var].type
                by_type[vtype].append((var, n))
                slot[f"{inst}.{var}"] = n
                shape = checked.shape(inst, var)
                n += math.prod(shape) if shape else 1
                wide = wide or not exact_in_float64(vtype, files[inst].fmi_version)
            self.reads[inst] = dict(by_type)
        self.command_names = list(sysdef.commands)
        self.command_start = n
        for sig in self.command_names:
            slot[f"{PORT_NAME}.{sig}"] = n
            n += 1
        self.slot = slot
        self.size = n
        self.bus_c = (c_double * max(n, 1))()
        self.bus = np.frombuffer(self.bus_c, dtype=np.float64)
        self.bus64 = Bus64(n) if wide else None
        self._checked = checked
        # inputs each instance must set: connection targets and command targets
        sources: dict[str, int] = {}
        origin: dict[str, str] = {}
        for c in sysdef.connections:
            sources[c.target] = self.slot_of(c.source)
            origin[c.target] = checked.signal(c.source, "source").instance
        for sig, ref in sysdef.commands.items():
            sources[ref] = slot[f"{PORT_NAME}.{sig}"]
            origin[ref] = PORT_NAME
        self.writes: dict[str, dict[str, list[tuple[str, int]]]] = defaultdict(lambda: defaultdict(list))
        self.sources: dict[str, set[str]] = defaultdict(set)
        for target, source_slot in sources.items():
            inst, var = split_ref(target, "target")
            self.sources[inst].add(origin[target])
            self.writes[inst][files[inst].variables[var].type].append((var, source_slot))
        # recording: arrays expand to one column per element; commands always recorded
        columns: list[str] = []
        slots: list[int] = []
        types: dict[str, str] = {}
        self.exact_columns: list[tuple[int, int, str]] = []
        for ref in sysdef.recorded:
            s = checked.signal(ref, "recorded variable")
            base = slot[f"{s.instance}.{s.info.name}"]
            if s.shape and not s.element:
                names = element_names(f"{s.instance}.{s.info.name}", s.shape)
                offsets = range(len(names))
            else:
                names = [ref]
                offsets = [s.offset]
            for name, off in zip(names, offsets):
                if name in types:  # an element also recorded as part of its whole array
                    continue
                if not exact_in_float64(s.info.type, files[s.instance].fmi_version):
                    self.exact_columns.append((len(columns), base + off, s.info.type))
                columns.append(name)
                slots.append(base + off)
                types[name] = s.info.type
        for sig in self.command_names:
            columns.append(f"{PORT_NAME}.{sig}")
            slots.append(slot[f"{PORT_NAME}.{sig}"])
            types[f"{PORT_NAME}.{sig}"] = "Float64"
        self.record_columns = columns
        self.record_slots = np.array(slots, dtype=np.intp)
        self.column_types = types

    def name_of_slot(self, slot: int) -> tuple[str, str]:
        """(instance, variable) of an FMU output slot (``var[i,...]`` for an array element)."""
        best = ("", "")
        for ref, first in self.slot.items():
            inst, var = split_ref(ref, "slot")
            if inst == PORT_NAME or first > slot:
                continue
            shape = self._checked.shape(inst, var)
            size = math.prod(shape) if shape else 1
            if slot < first + size:
                if not shape:
                    return inst, var
                return inst, element_names(var, shape)[slot - first]
        return best

    def slot_of(self, ref: str) -> int:
        """Slot of ``inst.var`` or of one element ``inst.var[i,j]`` (or ``port.<command>``)."""
        if ref in self.slot:
            return self.slot[ref]
        s = self._checked.signal(ref, "signal")
        return self.slot[f"{s.instance}.{s.info.name}"] + s.offset


__all__ = ["SignalBus"]
