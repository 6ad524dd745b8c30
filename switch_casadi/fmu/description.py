"""The FMU's variables, from the model's names, and its FMI 2.0 modelDescription.xml.

Every variable comes from the model by name: its states (and their derivatives), its scalar
parameters (unit, range and source from parameters.py), its inputs, its outputs and the terms
of its energy balance (``power.<term>`` of model.powers, ``energy.<store>`` of model.stored). Of
the model's per-drive inputs, ``act<j>.voltage_rate`` is held at 0 (an importer feeds the voltage
itself, continuously), ``act<j>.on`` becomes a Boolean input that the built-in supervisor can
override, and every ``act<j>.direction`` is driven by the FMU's direction relay: the enumeration
input ``direction`` (normal = +1, reverse = -1, the model's sign) is latched into the relay
(output ``relay``) at each switch-on and held until the next, as a point machine's relay holds
the last throw's direction (the screw lock holds that end; see drivetrain.lock_torque); before
the first switch-on the relay is at the parameter ``relay_start``. Every other model input (the
supply voltages, point loads) is a Real input. The supervisor adds its own discrete outputs
(closure, detection, cut-off and their times) and parameters (``supervise``,
``switch_on_voltage``).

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
from ..errors import ParameterError
from ..supervisor import SUPPLY_RANGE_V
from .units import base_exponents, modelica_name

SWITCH_ON_VOLTAGE = 1e-3   # V: default of the supervisor's switch-on threshold
OFF_REASONS = (("none", "the motor circuit has not been opened"),
               ("end_of_stroke", "cutoff_delay after closure (the end-of-stroke contact)"),
               ("overload_trip", "|current| > trip_current after the inrush blanking time"),
               ("timeout", "throw_timeout after switch-on without closure"))
# what the supervisor reports (Boolean outputs, then Real ones: the time each event happened)
DIRECTIONS = (("normal", 1, "blade A closes on its stock rail (toe_a = stroke): gap_a is watched"),
              ("reverse", -1, "blade B closes on its stock rail (toe_b = 0): gap_b is watched"))
START_POSITIONS = ("reverse", "normal")   # where the points are at t = 0 (export_fmu's start)
STATUS_FLAGS = (("switched_on", "a throw is under way: the supply magnitude exceeds switch_on_voltage"),
                ("detected", "detection made in this throw: the closing blade's toe (A normal, B reverse) came "
                             "within detection_gap of its stock rail"),
                ("closed", "closure in this throw: the closing blade's toe reached its stock rail (gap_a <= 0 "
                           "normal, gap_b <= 0 reverse)"),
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
    "toe_a": "toe of blade A: lateral position, 0 at rest, stroke against its stock rail (the normal end)",
    "toe_b": "toe of blade B: lateral position, 0 against its stock rail (the reverse end)",
    "toe_a_velocity": "toe of blade A: lateral velocity", "toe_b_velocity": "toe of blade B: lateral velocity",
    "gap_a": "gap between blade A's toe and its stock rail (stroke - toe_a): closes in a normal throw",
    "gap_b": "gap between blade B's toe and its stock rail (toe_b): closes in a reverse throw",
    "current": "motor current, summed over the drives",
    "supply_voltage": "supply of the first supplied drive: relay sign * on * its voltage (negative in a reverse throw)",
    "motor_speed": "motor speed of drive 0", "actuator_force": "force of the drives on the blades (eq 8)",
    "power": "electrical power supplied", "contact_force_a": "stock-rail contact force on blade A (eq 9)",
    "contact_force_b": "stock-rail contact force on blade B (eq 9)",
    "obstruction_force": "force of an obstruction in a gap (obstruction_gap > 0: A's, obstruction_gap_b > 0: B's)",
    "penetration_a": "blade A's penetration into its stock rail", "penetration_b": "blade B's penetration",
}


# the energy balance's terms (model.powers, model.stored); energy in: supply, conversion_mismatch, external_work
_POWER_TEXT = {
    "supply": "energy in: electrical power from the supply, summed over the drives",
    "copper_R_m": "lost: armature copper loss R_m i^2", "copper_R_brake": "lost: in the braking resistor after cut-off",
    "conversion_mismatch": "energy in: (K_t - K_e) i omega_m, mechanical power the motor delivers beyond what its "
                           "back EMF draws (0 for a power-consistent motor)",
    "motor_viscous": "lost: motor viscous friction D_m", "gear_viscous": "lost: gearbox viscous friction D_g",
    "screw_viscous": "lost: ball-screw viscous friction D_b", "shaft_damper": "lost: shaft damping C_s",
    "linkage_damper": "lost: linkage damping C_b", "lock": "lost: the non-back-drivable screw lock",
    "friction": "lost: slide-chair friction of both blades (eq 24)",
    "rayleigh_damping": "lost: the blades' Rayleigh damping (eq 26)", "bar_dampers": "lost: stretcher-bar dampers",
    "contact_damping": "lost: stock-rail contact damping (eq 9)", "obstruction_damping": "lost: obstruction damping",
    "external_work": "energy in: work of the external point loads",
}
_STORED_TEXT = {
    "magnetic": "armature inductance L_m i^2/2", "kinetic_drive": "rotor and gearbox inertia",
    "elastic_drive": "shaft twist and linkage spring", "kinetic_blades": "blades' kinetic energy v'Mv/2",
    "elastic_blades": "blades' bending energy", "elastic_bars": "stretcher-bar springs",
    "contact_springs": "stock-rail and obstruction contact springs",
}
ENERGY_BALANCE = ("energy balance: supply + conversion_mismatch + external_work = the other power.* terms + "
                  "d/dt of the sum of energy.*")


@dataclass
class Variable:
    name: str
    type: str            # Real, Boolean, Enumeration (an Integer of the named declared type)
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
    declared_type: str | None = None   # an Enumeration's type: ThrowDirection, CutOffReason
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
    direction_inputs: list[int] = field(default_factory=list)  # model input index of each act<j>.direction

    def group(self, name: str) -> list[Variable]:
        first, count = self.groups[name]
        return self.variables[first:first + count]


def layout(model, params, start: str = "reverse") -> Layout:
    """Every FMU variable of ``model``, with ``params`` as the parameters' start values and the states
    starting at the ``start`` end position (start_state)."""
    out = Layout(model)
    x_nominal, _ = model.nominal_magnitudes()
    x_start = start_state(model, params, start)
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
    out.direction_inputs = [model.inputs.index(f"act{j}.direction") for j in drives]
    out.real_inputs = [i for i in range(len(model.inputs))
                       if i not in held and i not in out.on_inputs and i not in out.direction_inputs]
    add("inputs", [Variable(model.inputs.names[i], "Real", "input", "continuous", _input_text(model.inputs.names[i]),
                            start=float(u_start[i]), unit=model.inputs.units[model.inputs.names[i]],
                            **input_range(model.inputs.names[i]))
                   for i in out.real_inputs])
    add("outputs", [Variable(name, "Real", "output", "continuous", _OUTPUT_TEXT.get(name, f"model output {name}"),
                             "calculated", unit=model.outputs.units[name]) for name in model.outputs])
    add("energy", [Variable(name, "Real", "output", "continuous", f"{text} ({ENERGY_BALANCE})", "calculated",
                            unit=unit) for name, text, unit in energy_terms(model)])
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
    relay = {"normal": 1, "reverse": -1}
    add("direction", [Variable("direction", "Enumeration", "input", "discrete",
                               "the throw direction commanded (normal: blade A closes, reverse: blade B closes); "
                               "the relay takes it at the next switch-on and holds it until the one after",
                               start=1, declared_type="ThrowDirection")])
    add("relay_start", [Variable("relay_start", "Enumeration", "parameter", "fixed",
                                 "the direction relay before the first switch-on: the end the points were last "
                                 "thrown to, which the screw lock holds (the start position of the states)", "exact",
                                 relay[start], declared_type="ThrowDirection")])
    add("relay", [Variable("relay", "Enumeration", "output", "discrete",
                           "the direction relay of every drive: the armature sees relay * on * act<j>.voltage, the "
                           "screw lock holds against rotation opposite to it, the supervisor watches its closing "
                           "blade", "calculated", declared_type="ThrowDirection")])
    add("off_reason", [Variable("off_reason", "Enumeration", "output", "discrete",
                                "why the supervisor opened the motor circuit in this throw", "calculated",
                                declared_type="CutOffReason")])
    counters = {"Real": 0, "Boolean": 0, "Enumeration": 0}
    for k, v in enumerate(out.variables):
        v.vr, v.index = counters[v.type], k + 1
        counters[v.type] += 1
    return out


def start_state(model, params, start: str):
    """The states at t = 0: the points at their ``start`` end, "reverse" (rest_state: blade B on its rail,
    unbent, ready for a normal throw) or "normal" (end_state("normal"): blade A on its rail, ready for
    a reverse throw), with ``params``."""
    if start not in START_POSITIONS:
        raise ParameterError(f"start = {start!r} is not allowed; use 'reverse' (blade B on its stock rail, the "
                             "rest state) or 'normal' (blade A on its stock rail, model.end_state('normal'))")
    return model.rest_state() if start == "reverse" else model.end_state("normal", params)


def energy_terms(model) -> list[tuple[str, str, str]]:
    """(FMU name, description, unit) of every power term and stored energy of the model's balance."""
    return ([(f"power.{n}", f"power: {_POWER_TEXT.get(n, n)}", "W") for n in model.powers]
            + [(f"energy.{n}", f"stored: {_STORED_TEXT.get(n, n)}", "J") for n in model.stored])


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


def input_range(name: str) -> dict:
    """The range an input is refused outside of, as the command line's: a supply voltage within
    supervisor.SUPPLY_RANGE_V (a controller brakes with negative volts); a point load unbounded."""
    if name.endswith(".voltage"):
        return {"min": SUPPLY_RANGE_V[0], "max": SUPPLY_RANGE_V[1]}
    return {}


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
    enumerations = (("ThrowDirection", "the points' direction relay", DIRECTIONS),
                    ("CutOffReason", "why the motor circuit opened",
                     [(name, value, text) for value, (name, text) in enumerate(OFF_REASONS)]))
    for type_name, text, items in enumerations:
        enum = ET.SubElement(ET.SubElement(types, "SimpleType", {"name": type_name, "description": text}),
                             "Enumeration")
        for name, value, item_text in items:
            ET.SubElement(enum, "Item", {"name": name, "value": str(value), "description": item_text})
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
    continuous = lay.group("outputs") + lay.group("energy")
    output_deps = {v.index: d for v, d in zip(continuous, functions.output_dependencies + functions.energy_dependencies,
                                              strict=True)}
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
    if v.declared_type:
        typed["declaredType"] = v.declared_type
    unit = modelica_name(v.unit) if v.unit else None
    if unit:
        typed["unit"] = unit
    if v.start is not None:
        typed["start"] = {"Boolean": "true" if v.start else "false", "Enumeration": str(v.start)}.get(
            v.type, repr(float(v.start)))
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
