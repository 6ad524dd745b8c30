"""The FMU's variables, from the model's names, and its FMI 2.0 modelDescription.xml.

Every variable comes from the model by name: its states (and their derivatives), its scalar
parameters (unit, range and source from parameters.py), its inputs and its outputs. Of the
model's per-drive inputs, ``act<j>.voltage_rate`` is held at 0 (an importer feeds the voltage
itself, continuously) and ``act<j>.on`` becomes a Boolean input that the built-in supervisor can
override; every other model input (the supply voltages, point loads) is a Real input. The
supervisor adds its own discrete outputs (closure, detection, cut-off and their times) and two
parameters of its own (``supervise``, ``switch_on_voltage``).

Value references are grouped by type (Real, Boolean, Integer, each numbered from 0) in the order
of ``Layout``; the C wrapper knows only the group offsets, which build.py writes into its
configuration header.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

from .. import __version__
from .. import parameters as params_mod
from .units import base_exponents, modelica_name

SWITCH_ON_VOLTAGE = 1e-3   # V: default of the supervisor's switch-on threshold
OFF_REASONS = (("none", "the motor circuit has not been opened"),
               ("end_of_stroke", "cutoff_delay after closure (the end-of-stroke contact)"),
               ("overload_trip", "|current| > trip_current after the inrush blanking time"),
               ("timeout", "throw_timeout after switch-on without closure"))
# what the supervisor reports (Boolean outputs, then Real ones: the time each event happened)
STATUS_FLAGS = (("switched_on", "a throw is under way: the supply magnitude exceeds switch_on_voltage"),
                ("detected", "detection made: the closing toe (blade A) came within detection_gap of its stock rail"),
                ("closed", "closure: the closing toe (blade A) reached its stock rail (gap_a <= 0)"),
                ("motor_on", "the motor circuit is closed (no supervisor cut-off, act<j>.on true)"))
EVENT_TIMES = (("switched_on_at", "time of the latest switch-on (-1 before the first)"),
               ("detected_at", "time detection was made in this throw (-1 until then)"),
               ("closed_at", "time of closure in this throw (-1 until then)"),
               ("motor_off_at", "time the supervisor opened the motor circuit in this throw (-1 until then)"))
_DRIVE_STATE_TEXT = {"current": "armature current (eq 1)", "omega_m": "motor speed (eqs 2-3)",
                     "omega_g": "gearbox input speed (eqs 5-6)",
                     "shaft_twist": "shaft twist theta_m - theta_g (eq 4)",
                     "x_nut": "ball-screw nut position (eq 8)"}
_OUTPUT_TEXT = {
    "toe_a": "toe of blade A (the closing blade): lateral position, 0 at rest, stroke at its stock rail",
    "toe_b": "toe of blade B: lateral position, 0 against its stock rail",
    "toe_a_velocity": "toe of blade A: lateral velocity", "toe_b_velocity": "toe of blade B: lateral velocity",
    "gap_a": "gap between blade A's toe and its stock rail (stroke - toe_a)",
    "current": "motor current, summed over the drives", "supply_voltage": "supply voltage at drive 0's motor",
    "motor_speed": "motor speed of drive 0", "actuator_force": "force of the drives on the blades (eq 8)",
    "power": "electrical power supplied", "contact_force_a": "stock-rail contact force on blade A (eq 9)",
    "contact_force_b": "stock-rail contact force on blade B (eq 9)",
    "obstruction_force": "force of an obstruction before blade A's rail (obstruction_gap > 0)",
    "penetration_a": "blade A's penetration into its stock rail", "penetration_b": "blade B's penetration",
}


@dataclass
class Variable:
    name: str
    type: str            # Real, Boolean, Enumeration
    causality: str
    variability: str
    description: str
    initial: str | None = None
    start: float | bool | None = None
    unit: str | None = None            # the project's unit string
    min: float | None = None
    max: float | None = None
    min_open: bool = False             # the value must exceed min (the FMU checks; FMI's min is inclusive)
    nominal: float | None = None
    derivative: int | None = None      # for a state derivative: the 0-based position of its state
    vr: int = -1                       # value reference within its type group
    index: int = -1                    # 1-based position in ModelVariables


@dataclass
class Layout:
    """The FMU's variables in ModelVariables order, and where each model quantity sits among them."""

    model: object
    variables: list[Variable] = field(default_factory=list)
    groups: dict[str, tuple[int, int]] = field(default_factory=dict)   # name -> (first index, count)
    real_inputs: list[int] = field(default_factory=list)    # model input index of each Real input
    on_inputs: list[int] = field(default_factory=list)      # model input index of each Boolean act<j>.on
    voltage_inputs: list[int] = field(default_factory=list)  # model input index of each act<j>.voltage

    def group(self, name: str) -> list[Variable]:
        first, count = self.groups[name]
        return self.variables[first:first + count]


def layout(model, params) -> Layout:
    """Every FMU variable of ``model``, with ``params`` as the parameters' start values."""
    out = Layout(model)
    x_nominal, _ = model.nominal_magnitudes()
    x_start = model.rest_state()
    u_start = model.input_vector()

    def add(group, variables):
        out.groups[group] = (len(out.variables), len(variables))
        out.variables.extend(variables)

    add("states", [Variable(name, "Real", "local", "continuous", state_text(name, model), "exact",
                            float(x_start[i]), model.states.units[name], nominal=float(x_nominal[i]))
                   for i, name in enumerate(model.states)])
    add("derivatives", [Variable(f"der({name})", "Real", "local", "continuous", f"time derivative of {name}",
                                 "calculated", unit=_per_second(model.states.units[name]), derivative=i)
                        for i, name in enumerate(model.states)])
    rows = {row["name"]: row for row in params_mod.describe()}
    add("parameters", [_parameter(name, rows[name], getattr(params, name)) for name in model.parameters])
    add("fmu_parameters", [Variable("switch_on_voltage", "Real", "parameter", "tunable",
                                    "FMU supervisor: the throw starts when the largest supply voltage magnitude "
                                    "rises above this, and the supervisor re-arms when it falls back below it",
                                    "exact", SWITCH_ON_VOLTAGE, "V", min=0.0)])
    drives = range(len(model.actuators))
    held = {model.inputs.index(f"act{j}.voltage_rate") for j in drives}
    out.on_inputs = [model.inputs.index(f"act{j}.on") for j in drives]
    out.voltage_inputs = [model.inputs.index(f"act{j}.voltage") for j in drives]
    out.real_inputs = [i for i in range(len(model.inputs)) if i not in held and i not in out.on_inputs]
    add("inputs", [Variable(model.inputs.names[i], "Real", "input", "continuous", _input_text(model.inputs.names[i]),
                            start=float(u_start[i]), unit=model.inputs.units[model.inputs.names[i]])
                   for i in out.real_inputs])
    add("outputs", [Variable(name, "Real", "output", "continuous", _OUTPUT_TEXT.get(name, f"model output {name}"),
                             "calculated", unit=model.outputs.units[name]) for name in model.outputs])
    add("event_times", [Variable(name, "Real", "output", "discrete", text, "calculated", unit="s")
                        for name, text in EVENT_TIMES])
    add("supervise", [Variable("supervise", "Boolean", "parameter", "tunable",
                               "FMU supervisor: open the motor circuit at end of stroke, overload or timeout "
                               "(false: only act<j>.on switches the motors)", "exact", True)])
    add("on_inputs", [Variable(model.inputs.names[i], "Boolean", "input", "discrete",
                               f"motor circuit of drive {j} closed (false: supply disconnected, armature shorted "
                               f"through R_brake, as at a cut-off)", start=True)
                      for j, i in enumerate(out.on_inputs)])
    add("status", [Variable(name, "Boolean", "output", "discrete", text, "calculated") for name, text in STATUS_FLAGS])
    add("off_reason", [Variable("off_reason", "Enumeration", "output", "discrete",
                                "why the supervisor opened the motor circuit in this throw", "calculated")])
    counters = {"Real": 0, "Boolean": 0, "Enumeration": 0}
    for k, v in enumerate(out.variables):
        v.vr, v.index = counters[v.type], k + 1
        counters[v.type] += 1
    return out


def _parameter(name: str, row: dict, value: float) -> Variable:
    unit = row["unit"]
    low = "(" if row["lo_open"] else "["
    text = f"[{row['group']}] {row['source']}; allowed {low}{row['lo']:g}, {row['hi']:g}]"
    return Variable(name, "Real", "parameter", "tunable", text, "exact", float(value), unit,
                    min=float(row["lo"]), max=float(row["hi"]), min_open=bool(row["lo_open"]))


def state_text(name: str, model) -> str:
    """What a state is, from its name: a blade DOF (A.w7, AB.w20 for a rigid bar's shared DOF) or a drive state."""
    match = re.fullmatch(r"(A|B|AB)\.(w|phi)(\d+)(_dot)?", name)
    if match:
        blade, kind, node, dot = match.groups()
        what = {"w": "lateral displacement", "phi": "rotation"}[kind]
        where = "blades A and B (joined by a rigid bar)" if blade == "AB" else f"blade {blade}"
        return (f"{where}, node {node} of {model.n_elements} (from the heel): {what}"
                + (" rate" if dot else ""))
    drive, _, state = name.partition(".")
    if drive.startswith("act") and state in _DRIVE_STATE_TEXT:
        return f"drive {drive[3:]}: {_DRIVE_STATE_TEXT[state]}"
    return f"state {name}"


def _input_text(name: str) -> str:
    drive, _, signal = name.partition(".")
    if signal == "voltage":
        return f"supply voltage of drive {drive[3:]} (the motor circuit's source, eq 1)"
    if name.startswith("F_"):
        return f"external lateral force on blade {name[2]} at node {name[3:]}"
    return f"model input {name}"


def _per_second(unit: str) -> str:
    return {"m": "m/s", "rad": "rad/s", "m/s": "m/s^2", "rad/s": "rad/s^2", "A": "A/s"}.get(unit, f"{unit}/s")


def model_description_xml(lay: Layout, functions, guid: str, sources: list[str], description: str) -> bytes:
    """modelDescription.xml (FMI 2.0, model exchange) of the layout."""
    from .functions import PREFIX
    n_states = lay.groups["states"][1]
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": f"{PREFIX} (switch-casadi)", "guid": guid, "description": description,
        "version": __version__, "generationTool": f"switch-casadi {__version__}",
        "variableNamingConvention": "structured",
        "numberOfEventIndicators": str(N_EVENT_INDICATORS), "license": "MIT"})
    me = ET.SubElement(root, "ModelExchange", {
        "modelIdentifier": PREFIX, "completedIntegratorStepNotNeeded": "true",
        "canNotUseMemoryManagementFunctions": "true", "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true", "providesDirectionalDerivative": "true"})
    files = ET.SubElement(me, "SourceFiles")
    for name in sources:
        ET.SubElement(files, "File", {"name": name})
    units = ET.SubElement(root, "UnitDefinitions")
    for unit in sorted({modelica_name(v.unit) for v in lay.variables if v.unit} - {None}):
        source = next(v.unit for v in lay.variables if v.unit and modelica_name(v.unit) == unit)
        element = ET.SubElement(units, "Unit", {"name": unit})
        ET.SubElement(element, "BaseUnit", {k: str(e) for k, e in base_exponents(source).items()})
    types = ET.SubElement(root, "TypeDefinitions")
    enum = ET.SubElement(ET.SubElement(types, "SimpleType", {"name": "CutOffReason"}), "Enumeration")
    for value, (name, text) in enumerate(OFF_REASONS):
        ET.SubElement(enum, "Item", {"name": name, "value": str(value), "description": text})
    logs = ET.SubElement(root, "LogCategories")
    for name, text in LOG_CATEGORIES:
        ET.SubElement(logs, "Category", {"name": name, "description": text})
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0", "stopTime": "6", "tolerance": "1e-06"})
    variables = ET.SubElement(root, "ModelVariables")
    for v in lay.variables:
        variables.append(_scalar_variable(v, lay, n_states))
    structure = ET.SubElement(root, "ModelStructure")
    known = [v.index for v in lay.group("states")] + [lay.group("inputs")[lay.real_inputs.index(i)].index
                                                      if i in lay.real_inputs else None
                                                      for i in range(len(lay.model.inputs))]
    outputs = ET.SubElement(structure, "Outputs")
    output_deps = {v.index: d for v, d in zip(lay.group("outputs"), functions.output_dependencies, strict=True)}
    for v in lay.variables:
        if v.causality == "output":
            deps = output_deps.get(v.index, [])   # discrete outputs change at events only
            ET.SubElement(outputs, "Unknown", {"index": str(v.index), "dependencies": _indices(deps, known)})
    derivatives = ET.SubElement(structure, "Derivatives")
    for v, deps in zip(lay.group("derivatives"), functions.derivative_dependencies, strict=True):
        ET.SubElement(derivatives, "Unknown", {"index": str(v.index), "dependencies": _indices(deps, known)})
    initial = ET.SubElement(structure, "InitialUnknowns")
    for v in lay.variables:
        if v.initial == "calculated":
            ET.SubElement(initial, "Unknown", {"index": str(v.index)})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _indices(deps: list[int], known: list[int | None]) -> str:
    """The ModelVariables indices of the knowns (states, Real inputs) among columns ``deps`` of [x; u]."""
    return " ".join(str(known[c]) for c in deps if known[c] is not None)


def _scalar_variable(v: Variable, lay: Layout, n_states: int) -> ET.Element:
    attrs = {"name": v.name, "valueReference": str(v.vr), "description": v.description,
             "causality": v.causality, "variability": v.variability}
    if v.initial and v.causality != "input":
        attrs["initial"] = v.initial
    element = ET.Element("ScalarVariable", attrs)
    typed: dict[str, str] = {}
    if v.type == "Enumeration":
        typed["declaredType"] = "CutOffReason"
    unit = modelica_name(v.unit) if v.unit else None
    if unit:
        typed["unit"] = unit
    if v.start is not None:
        typed["start"] = ("true" if v.start else "false") if v.type == "Boolean" else repr(float(v.start))
    for key in ("min", "max", "nominal"):
        value = getattr(v, key)
        if value is not None:
            typed[key] = repr(float(value))
    if v.derivative is not None:
        typed["derivative"] = str(lay.group("states")[v.derivative].index)
    ET.SubElement(element, v.type, typed)
    return element


N_EVENT_INDICATORS = 4   # closure, detection, overload, switch-on/off (the C wrapper's order)
LOG_CATEGORIES = (("logEvents", "supervisor events: switch-on, detection, closure, cut-off"),
                  ("logStatusError", "errors: bad parameter values, non-finite derivatives, misuse of the API"))
